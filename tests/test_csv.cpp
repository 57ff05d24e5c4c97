#include <catch2/catch.hpp>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <presentpostures/io/csv.hpp>
#include <random>
#include <sstream>
#include <string>
#include <string_view>

using namespace presentpostures;

TEST_CASE("decimal milliseconds parse exactly into nanoseconds", "[csv]") {
  Nanoseconds t{};
  REQUIRE(io::parse_decimal_ms("12", t));
  CHECK(t.count() == 12000000);
  REQUIRE(io::parse_decimal_ms("-3.5", t));
  CHECK(t.count() == -3500000);
  REQUIRE(io::parse_decimal_ms("1001.000250", t));
  CHECK(t.count() == 1001000250);
  REQUIRE(io::parse_decimal_ms("0.0000004", t));
  CHECK(t.count() == 0);
  REQUIRE(io::parse_decimal_ms("0.0000005", t));
  CHECK(t.count() == 1);  // rounded half away from zero
  REQUIRE(io::parse_decimal_ms(".5", t));
  CHECK(t.count() == 500000);
  // 0.1 ms has no exact double; the integer path has no rounding at all.
  REQUIRE(io::parse_decimal_ms("3600000.1", t));
  CHECK(t.count() == 3600000100000);
  for (const char* bad :
       {"", "-", ".", "1e3", "nan", "1.2.3", "12ms", "9223372036854.775808", "99999999999999999"})
    CHECK_FALSE(io::parse_decimal_ms(bad, t));
  REQUIRE(io::parse_decimal_ms("9223372036854.775807", t));
  CHECK(t.count() == 9223372036854775807);
}

TEST_CASE("CSV errors name the line and column", "[csv]") {
  std::istringstream input("t_ms,w\n1,2\n\n3,abc\n");
  io::CsvReader csv(input, "in.csv");
  csv.expect_header({"t_ms", "w"});
  REQUIRE(csv.next_row());
  CHECK(csv.number(1) == 2.0);
  REQUIRE(csv.next_row());  // the blank line is skipped
  CHECK(csv.line() == 4);
  try {
    (void)csv.number(1);
    FAIL("expected an InputError");
  } catch (const InputError& e) {
    CHECK(std::string(e.what()) == "in.csv:4:2: not a number: 'abc'");
    CHECK(*e.position().line == 4);
    CHECK(*e.position().column == 2);
  }
  CHECK_FALSE(csv.next_row());
}

TEST_CASE("CSV header and column-count problems", "[csv]") {
  std::istringstream empty("");
  io::CsvReader empty_csv(empty, "empty.csv");
  CHECK_THROWS_WITH(empty_csv.read_header(), "empty.csv:1: missing header line");

  std::istringstream wrong("a,b\n");
  io::CsvReader wrong_csv(wrong, "wrong.csv");
  CHECK_THROWS_WITH(wrong_csv.expect_header({"t_ms", "w"}),
                    "wrong.csv:1: expected header 't_ms,w', got 'a,b'");

  std::istringstream short_row("a,b\n1\n");
  io::CsvReader short_csv(short_row, "short.csv");
  short_csv.read_header();
  CHECK_THROWS_WITH(short_csv.next_row(), "short.csv:2: expected 2 columns, got 1");
  CHECK_THROWS_WITH(short_csv.column("z"), "short.csv:1: header has no column 'z'");

  std::istringstream numbers("n\n7\nnan\n-4\n");
  io::CsvReader numbers_csv(numbers, "n.csv");
  numbers_csv.read_header();
  REQUIRE(numbers_csv.next_row());
  CHECK(numbers_csv.integer(0, 0, 10) == 7);
  REQUIRE(numbers_csv.next_row());
  CHECK(std::isnan(numbers_csv.number(0)));
  CHECK_THROWS_WITH(numbers_csv.finite_number(0), "n.csv:3:1: not a finite number: 'nan'");
  REQUIRE(numbers_csv.next_row());
  CHECK_THROWS_WITH(numbers_csv.integer(0, 0, 10), "n.csv:4:1: integer out of range [0, 10]: -4");
}

TEST_CASE("decimal milliseconds format exactly and round-trip", "[csv]") {
  CHECK(io::format_decimal_ms(Nanoseconds(0)) == "0.000000");
  CHECK(io::format_decimal_ms(Nanoseconds(-12000500)) == "-12.000500");
  CHECK(io::format_decimal_ms(Nanoseconds(1)) == "0.000001");
  CHECK(io::format_decimal_ms(Nanoseconds(std::numeric_limits<std::int64_t>::min())) ==
        "-9223372036854.775808");
  for (const std::int64_t ns :
       {std::int64_t{123456789012345}, std::int64_t{-7}, std::numeric_limits<std::int64_t>::max()}) {
    Nanoseconds back{};
    REQUIRE(io::parse_decimal_ms(io::format_decimal_ms(Nanoseconds(ns)), back));
    CHECK(back.count() == ns);
  }
}

TEST_CASE("CsvWriter rows read back exactly through CsvReader", "[csv]") {
  std::mt19937_64 rng(20261221);
  std::uniform_int_distribution<std::uint64_t> bits;
  std::uniform_int_distribution<std::int64_t> ns(std::numeric_limits<std::int64_t>::min(),
                                                 std::numeric_limits<std::int64_t>::max());
  std::vector<double> values = {0.1,  -0.0, 1e-300,       5e-324, std::numeric_limits<double>::max(),
                                -1.5, 1e22, 123456789.125};
  while (values.size() < 20000) {
    // Random bit patterns: every exponent, subnormals; NaN and infinities handled below.
    const std::uint64_t b = bits(rng);
    double v = 0;
    std::memcpy(&v, &b, sizeof v);
    if (std::isfinite(v)) values.push_back(v);
  }
  std::vector<Nanoseconds> times;
  for (std::size_t i = 0; i < values.size(); ++i) times.emplace_back(ns(rng));
  std::ostringstream out;
  {
    io::CsvWriter csv(out);
    csv.field("t_ms").field("v").field("f").end_row();
    for (std::size_t i = 0; i < values.size(); ++i)
      csv.milliseconds(times[i]).number(values[i]).number(static_cast<float>(values[i])).end_row();
    csv.field("0.000000").field("nan").number(std::numeric_limits<double>::infinity()).end_row();
  }  // the destructor writes the rest
  std::istringstream in(out.str());
  io::CsvReader csv(in, "w.csv");
  csv.expect_header({"t_ms", "v", "f"});
  for (std::size_t i = 0; i < values.size(); ++i) {
    REQUIRE(csv.next_row());
    REQUIRE(csv.milliseconds(0) == times[i]);
    REQUIRE(csv.number(1) == values[i]);
    REQUIRE(static_cast<float>(csv.number(2)) == static_cast<float>(values[i]));
  }
  REQUIRE(csv.next_row());
  CHECK(std::isnan(csv.number(1)));
  CHECK(csv.number(2) == std::numeric_limits<double>::infinity());
  CHECK_FALSE(csv.next_row());
  // Shortest form, as a human would write it.
  std::ostringstream small;
  io::CsvWriter(small).number(0.1).number(-0.0).number(1e-5).number(2.5f).end_row();
  CHECK(small.str() == "0.1,-0,1e-05,2.5\n");
}

TEST_CASE("append_shortest writes the characters of std::to_chars", "[csv]") {
  // The fast path (detail::shortest_double_fast, normal doubles 1e-4 <= |v| < 2^52) against
  // std::to_chars, the oracle, on values of every kind it sees and its edges.
  std::mt19937_64 rng(20261222);
  std::uniform_int_distribution<std::uint64_t> bits;
  std::uniform_real_distribution<double> unit(0, 1);
  std::uniform_int_distribution<int> exponent(-16, 53), small_exponent(-6, 17);
  std::uniform_int_distribution<std::int64_t> integer(-(std::int64_t(1) << 53), std::int64_t(1) << 53);
  std::size_t fast = 0;
  const auto check = [&](double v) {
    char expected[64];
    const auto result = std::to_chars(expected, expected + sizeof expected, v);
    std::string text;
    io::append_shortest(text, v);
    char direct[64];
    if (io::detail::shortest_double_fast(direct, v) != nullptr) ++fast;
    if (text != std::string_view(expected, static_cast<std::size_t>(result.ptr - expected))) {
      std::printf("append_shortest(%a) = %s, to_chars: %.*s\n", v, text.c_str(),
                  static_cast<int>(result.ptr - expected), expected);
      return false;
    }
    return true;
  };
  for (int i = 0; i < 2'000'000; ++i) {
    double v = 0;
    switch (i % 8) {
      case 0: {  // any bit pattern
        const std::uint64_t b = bits(rng);
        std::memcpy(&v, &b, sizeof v);
        break;
      }
      case 1:  // uniform in [2^(e-1), 2^e): the fast range and beyond it
        v = std::ldexp(1 + unit(rng), exponent(rng) - 1);
        break;
      case 2:  // angles in degrees and positions in metres, as a BVH has
        v = (unit(rng) - 0.5) * 720;
        break;
      case 3:  // short decimals (0.1, 2.25, 1e-3): the digits are removed down to a few
        v = static_cast<double>(integer(rng) % 100000) * std::pow(10.0, -small_exponent(rng));
        break;
      case 4:  // integers up to 2^53
        v = static_cast<double>(integer(rng));
        break;
      case 5: {  // powers of two (the interval's lower half is half as wide) and neighbours
        const double p = std::ldexp(1.0, exponent(rng) - 4);
        v = (i / 8) % 3 == 0 ? p : (i / 8) % 3 == 1 ? std::nextafter(p, 0.0) : std::nextafter(p, 1e300);
        break;
      }
      case 6: {  // neighbours of short decimals (ties and interval ends)
        const double d = static_cast<double>(integer(rng) % 1000) * std::pow(10.0, -small_exponent(rng));
        v = (i / 8) % 2 == 0 ? std::nextafter(d, 0.0) : std::nextafter(d, 1e300);
        break;
      }
      default: {  // the edges of the fast range
        const double edges[] = {1e-4,
                                0.0001000000000000001,
                                4503599627370496.0,
                                4503599627370495.5,
                                9.999999999999999e-05,
                                1,
                                10,
                                0.5,
                                1e15,
                                1e16};
        v = std::nextafter(edges[(i / 8) % 10], (i / 80) % 2 ? 0.0 : 1e300);
        if ((i / 160) % 2) v = -v;
      }
    }
    REQUIRE(check(v));
  }
  for (const double v : {0.0,
                         -0.0,
                         0.1,
                         0.2,
                         0.3,
                         1.0 / 3,
                         2.0 / 3,
                         123456.789,
                         1e-4,
                         0.0001,
                         1.5e-4,
                         4503599627370495.5,
                         4503599627370496.0,
                         9007199254740993.0,
                         1e22,
                         5e-324,
                         std::numeric_limits<double>::max(),
                         std::numeric_limits<double>::min(),
                         std::numeric_limits<double>::infinity(),
                         std::numeric_limits<double>::quiet_NaN()})
    REQUIRE(check(v));
  // Most values went through the fast path (else this test would test std::to_chars with itself).
  CHECK(fast > 1'000'000);
}

TEST_CASE("append_fixed prints as printf %.*f", "[csv]") {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> mantissa(-1, 1);
  std::uniform_int_distribution<int> exponent(-8, 12), decimals(0, 6);
  for (int i = 0; i < 20000; ++i) {
    const double v = i == 0 ? 0.125 : i == 1 ? -0.005 : mantissa(rng) * std::pow(10.0, exponent(rng));
    const int d = decimals(rng);
    char expected[400];
    std::snprintf(expected, sizeof expected, "%.*f", d, v);
    std::string text;
    io::append_fixed(text, v, d);
    REQUIRE(text == expected);
  }
}

TEST_CASE("ChunkedWriter writes in order, in chunks, and the rest on flush", "[csv]") {
  // A stream buffer that counts the write calls reaching it.
  struct CountingBuffer : std::stringbuf {
    int writes = 0;
    std::streamsize xsputn(const char* s, std::streamsize n) override {
      ++writes;
      return std::stringbuf::xsputn(s, n);
    }
  } buffer;
  std::ostream out(&buffer);
  io::ChunkedWriter writer(out, 100);
  std::string expected;
  for (int i = 0; i < 1000; ++i) {
    io::append_integer(writer.text(), i);
    writer.text() += ' ';
    writer.write_if_full();
    expected += std::to_string(i) + ' ';
  }
  CHECK(buffer.writes > 0);
  CHECK(buffer.writes <= static_cast<int>(expected.size() / 100));
  CHECK(buffer.str().size() < expected.size());
  writer.flush();
  CHECK(buffer.str() == expected);
}
