// XDF writer and streaming reader (io/xdf.hpp): round trips checked by our
// reader and by an independent one (libxdf), truncation at every byte,
// flipped bytes, forged length fields, hand-made files with the encodings
// our writer never produces (8-byte lengths, deduced time stamps).

#include <xdf.h>

#include <unistd.h>
#include <algorithm>
#include <catch2/catch.hpp>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <presentpostures/io/xdf.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

using namespace presentpostures;
using namespace presentpostures::io;

namespace {

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("pp_test_xdf_" + std::to_string(::getpid()) + "_" + name))
      .string();
}

std::string file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

/// double -> float as x86 converts (overflow to infinity), without the UB
/// of an out-of-range conversion.
float to_float(double v) {
  if (v > std::numeric_limits<float>::max()) return std::numeric_limits<float>::infinity();
  if (v < -std::numeric_limits<float>::max()) return -std::numeric_limits<float>::infinity();
  return static_cast<float>(v);
}

bool same_bits(double a, double b) {
  std::uint64_t x = 0, y = 0;
  std::memcpy(&x, &a, 8);
  std::memcpy(&y, &b, 8);
  return x == y;
}

struct Chunk {
  XdfTag tag;
  std::uint64_t offset, size;
  std::uint32_t stream_id;
  XmlFields fields;
  std::vector<double> timestamps, values;
  std::vector<std::int64_t> int64_values;
  std::vector<std::string> strings;
  double collection_time, offset_value;
};

struct ReadResult {
  std::vector<Chunk> chunks;
  XdfEnd end = XdfEnd::not_yet;
  std::uint64_t stopped_at = 0;
  std::optional<std::uint64_t> error_offset;
  std::string error;
};

ReadResult read_all(const std::string& bytes, XdfReaderLimits limits = {}) {
  ReadResult result;
  std::istringstream in(bytes, std::ios::binary);
  try {
    XdfReader reader(in, "test.xdf", limits);
    while (const XdfChunk* c = reader.next())
      result.chunks.push_back(Chunk{c->tag, c->offset, c->size, c->stream_id, c->fields, c->timestamps,
                                    c->values, c->int64_values, c->strings, c->collection_time,
                                    c->offset_value});
    result.end = reader.end();
    result.stopped_at = reader.stopped_at();
  } catch (const InputError& e) {
    result.error_offset = e.position().byte_offset;
    result.error = e.what();
  }
  return result;
}

bool same_chunk(const Chunk& a, const Chunk& b) {
  if (a.tag != b.tag || a.offset != b.offset || a.size != b.size || a.stream_id != b.stream_id) return false;
  if (a.fields != b.fields || a.strings != b.strings || a.int64_values != b.int64_values) return false;
  if (a.timestamps.size() != b.timestamps.size() || a.values.size() != b.values.size()) return false;
  for (std::size_t i = 0; i < a.timestamps.size(); ++i)
    if (!same_bits(a.timestamps[i], b.timestamps[i])) return false;
  for (std::size_t i = 0; i < a.values.size(); ++i)
    if (!same_bits(a.values[i], b.values[i])) return false;
  return same_bits(a.collection_time, b.collection_time) && same_bits(a.offset_value, b.offset_value);
}

/// What the test wrote, per stream, to compare against any reader.
struct Expected {
  XdfStreamInfo info;
  std::vector<double> timestamps;
  std::vector<double> values;
  std::vector<std::int64_t> int64_values;
  std::vector<std::string> strings;
  std::vector<std::pair<double, double>> clock_offsets;
};

struct Written {
  std::string path;
  std::vector<Expected> streams;  // index = stream id - 1
};

/// A file with every format, several chunks per stream, clock offsets, edge
/// values (NaN, -0, inf, denormals, integer extremes), empty and long strings.
Written write_reference_file(const std::string& name, std::uint32_t seed) {
  Written w;
  w.path = temp_path(name);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(-1e3, 1e3);
  XdfWriterOptions options;
  options.flush_interval = std::chrono::hours(1);  // chunks cut by the explicit flush() below
  options.fsync_interval = std::chrono::nanoseconds(-1);
  options.max_chunk_bytes = 2000;
  XdfWriter writer(w.path, options, {{"recording", "reference"}});

  const auto add = [&](const std::string& stream_name, XdfFormat format, std::uint32_t channels,
                       double srate) {
    XdfStreamInfo info;
    info.name = stream_name;
    info.type = "Test";
    info.source_id = "src-" + stream_name;
    info.format = format;
    info.channel_count = channels;
    info.nominal_srate = srate;
    for (std::uint32_t c = 0; c < channels; ++c)
      info.channel_labels.push_back("ch<" + std::to_string(c) + ">&");
    info.desc = {{"note", "a \"quoted\" <note> & more"}};
    const std::uint32_t id = writer.add_stream(info, 12.5);
    REQUIRE(id == w.streams.size() + 1);
    w.streams.push_back(Expected{info, {}, {}, {}, {}, {}});
    return id;
  };
  const auto d64 = add("double", XdfFormat::double64, 3, 100.0);
  const auto f32 = add("float", XdfFormat::float32, 2, 0.0);
  const auto i8 = add("int8", XdfFormat::int8, 1, 0.0);
  const auto i16 = add("int16", XdfFormat::int16, 1, 0.0);
  const auto i32 = add("int32", XdfFormat::int32, 1, 0.0);
  const auto i64 = add("int64", XdfFormat::int64, 2, 0.0);
  const auto str = add("markers", XdfFormat::string, 1, 0.0);

  const std::vector<double> specials{
      std::numeric_limits<double>::quiet_NaN(),  -0.0,
      std::numeric_limits<double>::infinity(),   -std::numeric_limits<double>::infinity(),
      std::numeric_limits<double>::denorm_min(), std::numeric_limits<double>::max()};
  double t = 1000.0;
  for (int i = 0; i < 400; ++i) {
    t += 0.001 + 0.0001 * (i % 7);
    std::vector<double> v{
        uniform(rng), uniform(rng),
        i < static_cast<int>(specials.size()) ? specials[static_cast<std::size_t>(i)] : uniform(rng)};
    writer.push_sample(d64, t, v);
    auto& e = w.streams[d64 - 1];
    e.timestamps.push_back(t);
    e.values.insert(e.values.end(), v.begin(), v.end());

    if (i % 2 == 0) {
      const std::vector<float> f{static_cast<float>(uniform(rng)),
                                 i == 0 ? std::numeric_limits<float>::denorm_min() : 1.5f};
      writer.push_sample(f32, t + 0.0002, f);
      auto& ef = w.streams[f32 - 1];
      ef.timestamps.push_back(t + 0.0002);
      for (const float x : f) ef.values.push_back(x);
    }
    if (i % 5 == 0) {
      const auto k = i / 5;
      const double v8 = k == 0 ? -128 : (k == 1 ? 127 : k % 100 - 50);
      const double v16 = k == 0 ? -32768 : (k == 1 ? 32767 : k * 31 - 1000);
      const double v32 = k == 0 ? -2147483648.0 : (k == 1 ? 2147483647.0 : k * 123457.0);
      writer.push_sample(i8, t, &v8, 1);
      writer.push_sample(i16, t, &v16, 1);
      writer.push_sample(i32, t, &v32, 1);
      for (const auto& [id, value] : {std::pair{i8, v8}, std::pair{i16, v16}, std::pair{i32, v32}}) {
        w.streams[id - 1].timestamps.push_back(t);
        w.streams[id - 1].values.push_back(value);
      }
      const std::vector<std::int64_t> v64{
          k == 0 ? std::numeric_limits<std::int64_t>::min() : k * 1000003LL,
          k == 0 ? std::numeric_limits<std::int64_t>::max() : (std::int64_t{1} << 53) + 1};
      writer.push_sample(i64, t, v64);
      w.streams[i64 - 1].timestamps.push_back(t);
      w.streams[i64 - 1].int64_values.insert(w.streams[i64 - 1].int64_values.end(), v64.begin(), v64.end());
    }
    if (i % 40 == 0) {
      std::string text =
          "{\"event\":\"e" + std::to_string(i) + "\",\"text\":\"\\u00e9 \xc3\xa9 \\\"q\\\" \\n\"}";
      if (i == 40) text.clear();
      if (i == 80) text.assign(300, 'x');  // 4-byte string length
      writer.push_string(str, t, text);
      w.streams[str - 1].timestamps.push_back(t);
      w.streams[str - 1].strings.push_back(text);
    }
    if (i % 100 == 99) writer.flush();
    if (i == 150) {
      writer.push_clock_offset(d64, t, 0.25);
      w.streams[d64 - 1].clock_offsets.emplace_back(t, 0.25);
    }
  }
  writer.close();
  return w;
}

/// Concatenates the samples of every Samples chunk per stream.
std::vector<Expected> collect(const ReadResult& result, std::size_t stream_count) {
  std::vector<Expected> got(stream_count);
  for (const auto& c : result.chunks) {
    if (c.stream_id == 0 || c.stream_id > stream_count) continue;
    auto& g = got[c.stream_id - 1];
    if (c.tag == XdfTag::samples) {
      g.timestamps.insert(g.timestamps.end(), c.timestamps.begin(), c.timestamps.end());
      g.values.insert(g.values.end(), c.values.begin(), c.values.end());
      g.int64_values.insert(g.int64_values.end(), c.int64_values.begin(), c.int64_values.end());
      g.strings.insert(g.strings.end(), c.strings.begin(), c.strings.end());
    } else if (c.tag == XdfTag::clock_offset) {
      g.clock_offsets.emplace_back(c.collection_time, c.offset_value);
    }
  }
  return got;
}

bool same_samples(const Expected& a, const Expected& b) {
  if (a.timestamps.size() != b.timestamps.size() || a.values.size() != b.values.size()) return false;
  for (std::size_t i = 0; i < a.timestamps.size(); ++i)
    if (!same_bits(a.timestamps[i], b.timestamps[i])) return false;
  for (std::size_t i = 0; i < a.values.size(); ++i)
    if (!same_bits(a.values[i], b.values[i])) return false;
  return a.int64_values == b.int64_values && a.strings == b.strings && a.clock_offsets == b.clock_offsets;
}

/// Rewrites every chunk length of a file with the 8-byte encoding.
std::string with_8_byte_lengths(const std::string& bytes) {
  const ReadResult parsed = read_all(bytes);
  REQUIRE(parsed.end == XdfEnd::clean);
  std::string out = "XDF:";
  for (const auto& c : parsed.chunks) {
    const std::string chunk =
        bytes.substr(static_cast<std::size_t>(c.offset), static_cast<std::size_t>(c.size));
    const auto length_bytes = static_cast<unsigned char>(chunk[0]);
    const std::string rest = chunk.substr(1 + length_bytes);
    out += static_cast<char>(8);
    io::detail::append_le(out, static_cast<std::uint64_t>(rest.size()));
    out += rest;
  }
  return out;
}

}  // namespace

TEST_CASE("round trip through our reader: every sample, bit for bit", "[xdf]") {
  const Written w = write_reference_file("roundtrip.xdf", 1);
  const std::string bytes = file_bytes(w.path);
  const ReadResult result = read_all(bytes);
  REQUIRE(result.error.empty());
  CHECK(result.end == XdfEnd::clean);
  CHECK(result.stopped_at == bytes.size());

  const auto got = collect(result, w.streams.size());
  for (std::size_t s = 0; s < w.streams.size(); ++s) {
    INFO("stream " << s + 1 << " " << w.streams[s].info.name);
    CHECK(same_samples(got[s], w.streams[s]));
  }

  std::istringstream in(bytes, std::ios::binary);
  XdfReader reader(in, "roundtrip.xdf");
  std::size_t footers = 0, boundaries = 0, samples_chunks = 0;
  while (const XdfChunk* c = reader.next()) {
    if (c->tag == XdfTag::samples) ++samples_chunks;
    if (c->tag == XdfTag::boundary) ++boundaries;
    if (c->tag == XdfTag::stream_footer) {
      ++footers;
      const auto& e = w.streams[c->stream_id - 1];
      const auto count = std::find_if(c->fields.begin(), c->fields.end(),
                                      [](const auto& f) { return f.first == "sample_count"; });
      REQUIRE(count != c->fields.end());
      CHECK(count->second == std::to_string(e.timestamps.size()));
    }
  }
  CHECK(footers == w.streams.size());
  CHECK(boundaries >= 1);
  CHECK(samples_chunks > w.streams.size());  // several chunks per stream
  REQUIRE(reader.streams().size() == w.streams.size());
  for (const auto& [id, info] : reader.streams()) {
    const auto& e = w.streams[id - 1].info;
    CHECK(info.name == e.name);
    CHECK(info.type == e.type);
    CHECK(info.source_id == e.source_id);
    CHECK(info.format == e.format);
    CHECK(info.channel_count == e.channel_count);
    CHECK(info.nominal_srate == e.nominal_srate);
    CHECK(info.channel_labels == e.channel_labels);
    CHECK(info.desc == e.desc);
    CHECK(reader.footer_seen(id));
  }
  const XmlFields& header = reader.file_header_fields();
  CHECK(header == XmlFields{{"version", "1.0"}, {"recording", "reference"}});
  std::filesystem::remove(w.path);
}

TEST_CASE("libxdf reads what we write: every sample (as float, its storage type)", "[xdf][libxdf]") {
  const Written w = write_reference_file("libxdf.xdf", 2);
  Xdf x;
  REQUIRE(x.load_xdf(w.path) == 0);
  REQUIRE(x.streams.size() == w.streams.size());
  for (std::size_t s = 0; s < w.streams.size(); ++s) {
    const auto& e = w.streams[s];
    const auto& got = x.streams[s];
    INFO("stream " << s + 1 << " " << e.info.name);
    CHECK(got.info.name == e.info.name);
    CHECK(got.info.type == e.info.type);
    CHECK(got.info.channel_format == std::string(xdf_format_name(e.info.format)));
    CHECK(got.info.channel_count == static_cast<int>(e.info.channel_count));
    CHECK(got.info.nominal_srate == e.info.nominal_srate);
    REQUIRE(got.info.channels.size() == e.info.channel_count);
    for (std::size_t c = 0; c < e.info.channel_count; ++c)
      CHECK(got.info.channels[c].at("label") == e.info.channel_labels[c]);
    CHECK(got.info.sample_count == static_cast<int>(e.timestamps.size()));
    if (e.info.format == XdfFormat::string) {
      // libxdf puts string samples into eventMap (text, time stamp, stream index).
      std::vector<std::pair<std::string, double>> events;
      for (const auto& ev : x.eventMap)
        if (ev.second == static_cast<int>(s)) events.emplace_back(ev.first.first, ev.first.second);
      REQUIRE(events.size() == e.strings.size());
      for (std::size_t i = 0; i < events.size(); ++i) {
        CHECK(events[i].first == e.strings[i]);
        CHECK(same_bits(events[i].second, e.timestamps[i]));
      }
      continue;
    }
    // libxdf applies ClockOffset chunks (LSL semantics: add the offset in
    // effect); stream 1 has one offset of 0.25 s, so every stamp moves by it.
    REQUIRE(got.time_stamps.size() == e.timestamps.size());
    double shift = 0.0;
    if (!e.clock_offsets.empty()) {
      REQUIRE(got.clock_times.size() == 1);
      CHECK(got.clock_times[0] == e.clock_offsets[0].first);
      CHECK(got.clock_values[0] == e.clock_offsets[0].second);
      shift = e.clock_offsets[0].second;
    }
    for (std::size_t i = 0; i < e.timestamps.size(); ++i)
      CHECK(got.time_stamps[i] == e.timestamps[i] + shift);
    // libxdf stores every value as float (std::vector<std::vector<float>>).
    REQUIRE(got.time_series.size() == e.info.channel_count);
    const std::size_t n = e.timestamps.size();
    for (std::size_t c = 0; c < e.info.channel_count; ++c) {
      REQUIRE(got.time_series[c].size() == n);
      for (std::size_t i = 0; i < n; ++i) {
        const float expected = e.info.format == XdfFormat::int64
                                   ? static_cast<float>(e.int64_values[i * e.info.channel_count + c])
                                   : to_float(e.values[i * e.info.channel_count + c]);
        const float actual = got.time_series[c][i];
        if (std::isnan(expected))
          CHECK(std::isnan(actual));
        else
          CHECK(actual == expected);
      }
    }
  }
  std::filesystem::remove(w.path);
}

TEST_CASE("8-byte chunk lengths and deduced time stamps are read as the spec says", "[xdf]") {
  const Written w = write_reference_file("long_lengths.xdf", 3);
  const std::string bytes = file_bytes(w.path);
  const std::string long_form = with_8_byte_lengths(bytes);
  REQUIRE(long_form.size() > bytes.size());
  const ReadResult a = read_all(bytes);
  const ReadResult b = read_all(long_form);
  REQUIRE(b.error.empty());
  CHECK(b.end == XdfEnd::clean);
  const auto got_a = collect(a, w.streams.size());
  const auto got_b = collect(b, w.streams.size());
  for (std::size_t s = 0; s < w.streams.size(); ++s) CHECK(same_samples(got_a[s], got_b[s]));

  const std::string long_path = temp_path("long_lengths_8.xdf");
  write_bytes(long_path, long_form);
  Xdf x;
  REQUIRE(x.load_xdf(long_path) == 0);
  REQUIRE(x.streams.size() == w.streams.size());
  CHECK(x.streams[0].time_stamps.size() == w.streams[0].timestamps.size());

  // A hand-made stream at 10 Hz whose 2nd and 3rd samples carry no stamp:
  // they are previous + 1/srate.
  std::string file = "XDF:";
  const auto chunk = [&](XdfTag tag, const std::string& content) {
    io::detail::append_varlen(file, 2 + content.size());
    io::detail::append_le(file, static_cast<std::uint16_t>(tag));
    file += content;
  };
  chunk(XdfTag::file_header, "<?xml version=\"1.0\"?><info><version>1.0</version></info>");
  std::string header;
  io::detail::append_le(header, std::uint32_t{7});
  header +=
      "<info><name>n</name><channel_count>1</channel_count><nominal_srate>10</nominal_srate>"
      "<channel_format>int16</channel_format></info>";
  chunk(XdfTag::stream_header, header);
  std::string samples;
  io::detail::append_le(samples, std::uint32_t{7});
  io::detail::append_varlen(samples, 3);
  samples += static_cast<char>(8);
  io::detail::append_f64(samples, 5.0);
  io::detail::append_le(samples, std::uint16_t{1});
  for (const std::uint16_t v : {std::uint16_t{2}, std::uint16_t{0xFFFF}}) {
    samples += static_cast<char>(0);
    io::detail::append_le(samples, v);
  }
  chunk(XdfTag::samples, samples);
  const ReadResult hand = read_all(file);
  REQUIRE(hand.error.empty());
  REQUIRE(hand.chunks.size() == 3);
  const Chunk& s = hand.chunks[2];
  CHECK(s.timestamps == std::vector<double>{5.0, 5.0 + 0.1, 5.0 + 0.1 + 0.1});
  CHECK(s.values == std::vector<double>{1, 2, -1});
  std::filesystem::remove(w.path);
  std::filesystem::remove(long_path);
}

TEST_CASE("truncation at every byte offset recovers every complete chunk", "[xdf][corrupt]") {
  const Written w = write_reference_file("truncate.xdf", 4);
  const std::string bytes = file_bytes(w.path);
  const ReadResult full = read_all(bytes);
  REQUIRE(full.end == XdfEnd::clean);
  std::vector<std::uint64_t> boundaries{4};
  for (const auto& c : full.chunks) boundaries.push_back(c.offset + c.size);

  // Every cut inside the last 12 chunks (the samples, the footers, the
  // boundary) and inside the header chunks.
  const std::uint64_t from = full.chunks[full.chunks.size() - 12].offset;
  std::vector<std::uint64_t> cuts;
  for (std::uint64_t cut = 0; cut < full.chunks[8].offset; ++cut) cuts.push_back(cut);
  for (std::uint64_t cut = from; cut <= bytes.size(); ++cut) cuts.push_back(cut);
  for (const std::uint64_t cut : cuts) {
    INFO("cut at " << cut);
    const ReadResult r = read_all(bytes.substr(0, static_cast<std::size_t>(cut)));
    if (cut == 0) {
      CHECK(r.error_offset == std::uint64_t{0});  // an empty file is not XDF
      continue;
    }
    REQUIRE(r.error.empty());
    const auto complete =
        *std::prev(std::upper_bound(boundaries.begin(), boundaries.end(), std::max<std::uint64_t>(cut, 4)));
    const std::uint64_t expected_stop = cut < 4 ? 0 : complete;
    CHECK(r.stopped_at == expected_stop);
    CHECK(r.end == (cut == expected_stop ? XdfEnd::clean : XdfEnd::truncated));
    std::size_t n = 0;
    while (n < full.chunks.size() && full.chunks[n].offset + full.chunks[n].size <= cut) ++n;
    REQUIRE(r.chunks.size() == n);
    for (std::size_t i = 0; i < n; ++i) CHECK(same_chunk(r.chunks[i], full.chunks[i]));
  }
  std::filesystem::remove(w.path);
}

TEST_CASE("flipped bytes: a clear error with an offset or valid chunks, never a crash", "[xdf][corrupt]") {
  const Written w = write_reference_file("flip.xdf", 5);
  const std::string bytes = file_bytes(w.path);
  const ReadResult full = read_all(bytes);
  REQUIRE(full.end == XdfEnd::clean);
  std::mt19937 rng(77);
  std::size_t errors = 0;
  for (std::size_t pos = 0; pos < bytes.size(); pos += 1 + rng() % 11) {
    std::string damaged = bytes;
    damaged[pos] = static_cast<char>(damaged[pos] ^ static_cast<char>(1u << (rng() % 8)));
    const ReadResult r = read_all(damaged);
    INFO("flipped byte " << pos);
    if (!r.error.empty()) {
      ++errors;
      REQUIRE(r.error_offset.has_value());
      CHECK(*r.error_offset <= bytes.size());
    }
    // Chunks that end before the flipped byte are unchanged.
    for (std::size_t i = 0; i < r.chunks.size() && i < full.chunks.size(); ++i)
      if (full.chunks[i].offset + full.chunks[i].size <= pos) CHECK(same_chunk(r.chunks[i], full.chunks[i]));
  }
  CHECK(errors > 0);
  std::filesystem::remove(w.path);
}

TEST_CASE("forged length fields are refused before anything is allocated", "[xdf][corrupt]") {
  const Written w = write_reference_file("forged.xdf", 6);
  const std::string bytes = file_bytes(w.path);
  const ReadResult full = read_all(bytes);
  REQUIRE(full.end == XdfEnd::clean);
  // The first Samples chunk, in the middle of the file.
  const auto it = std::find_if(full.chunks.begin(), full.chunks.end(),
                               [](const Chunk& c) { return c.tag == XdfTag::samples; });
  REQUIRE(it != full.chunks.end());
  const auto at = static_cast<std::size_t>(it->offset);
  const std::string rest = bytes.substr(at + 1 + static_cast<unsigned char>(bytes[at]));

  SECTION("a huge chunk length: error at the chunk, nothing allocated") {
    for (const std::uint64_t length : {std::uint64_t{1} << 62, ~std::uint64_t{0}, std::uint64_t{1} << 40}) {
      std::string forged = bytes.substr(0, at);
      forged += static_cast<char>(8);
      io::detail::append_le(forged, length);
      forged += rest;
      const ReadResult r = read_all(forged);
      CHECK(r.error_offset == std::uint64_t{at});
      CHECK(r.chunks.size() == static_cast<std::size_t>(it - full.chunks.begin()));
    }
  }
  SECTION("a length within the cap but beyond the file: truncated there") {
    std::string forged = bytes.substr(0, at);
    forged += static_cast<char>(4);
    io::detail::append_le(forged, static_cast<std::uint32_t>(bytes.size() * 2));
    forged += rest;
    const ReadResult r = read_all(forged);
    CHECK(r.error.empty());
    CHECK(r.end == XdfEnd::truncated);
    CHECK(r.stopped_at == at);
  }
  SECTION("a huge sample count inside a chunk") {
    std::string forged = bytes;
    const std::size_t count_at = at + 1 + static_cast<unsigned char>(bytes[at]) + 2 + 4;
    REQUIRE(forged[count_at] == 1);
    forged[count_at + 1] = static_cast<char>(0xFF);
    const ReadResult r = read_all(forged);
    CHECK(r.error_offset.has_value());
    CHECK(r.error.find("does not fit") != std::string::npos);
  }
  SECTION("a cap smaller than a chunk") {
    XdfReaderLimits limits;
    limits.max_chunk_bytes = 100;
    const ReadResult r = read_all(bytes, limits);
    CHECK(r.error.find("exceeds the limit") != std::string::npos);
  }
  SECTION("a forged channel count in the stream header") {
    std::string file = "XDF:";
    const auto chunk = [&](XdfTag tag, const std::string& content) {
      io::detail::append_varlen(file, 2 + content.size());
      io::detail::append_le(file, static_cast<std::uint16_t>(tag));
      file += content;
    };
    chunk(XdfTag::file_header, "<info><version>1.0</version></info>");
    std::string header;
    io::detail::append_le(header, std::uint32_t{1});
    header +=
        "<info><channel_count>4000000000</channel_count><channel_format>double64</channel_format></info>";
    chunk(XdfTag::stream_header, header);
    const ReadResult r = read_all(file);
    CHECK(r.error.find("channel_count") != std::string::npos);
  }
  std::filesystem::remove(w.path);
}

TEST_CASE("files that are not XDF or are corrupt in the middle name the byte offset", "[xdf][corrupt]") {
  CHECK(read_all("").error_offset == std::uint64_t{0});
  CHECK(read_all("PK\x03\x04 not xdf").error.find("not an XDF file") != std::string::npos);
  const ReadResult prefix = read_all("XD");
  CHECK(prefix.error.empty());
  CHECK(prefix.end == XdfEnd::truncated);
  CHECK(prefix.stopped_at == 0);

  std::string file = "XDF:";
  const auto chunk = [&](std::uint16_t tag, const std::string& content) {
    io::detail::append_varlen(file, 2 + content.size());
    io::detail::append_le(file, tag);
    file += content;
  };
  chunk(1, "<info><version>1.0</version></info>");
  const std::size_t good = file.size();
  SECTION("length byte count 3") {
    file += "\x03zzz";
    CHECK(read_all(file).error_offset == std::uint64_t{good});
  }
  SECTION("unknown tag") {
    chunk(9, "abc");
    CHECK(read_all(file).error_offset == std::uint64_t{good + 2});
  }
  SECTION("samples of an undeclared stream") {
    std::string content;
    io::detail::append_le(content, std::uint32_t{3});
    content += "\x01\x00";
    chunk(3, content);
    CHECK(read_all(file).error.find("no StreamHeader") != std::string::npos);
  }
  SECTION("malformed XML") {
    chunk(2, std::string("\x01\x00\x00\x00", 4) + "<info><name>x</nam></info>");
    const ReadResult r = read_all(file);
    CHECK(r.error.find("XML") != std::string::npos);
    CHECK(r.error_offset > std::uint64_t{good});
  }
  SECTION("a boundary chunk with a wrong UUID") {
    chunk(5, std::string(16, 'u'));
    CHECK(read_all(file).error_offset == std::uint64_t{good});
  }
  SECTION("a chunk before the file header") {
    std::string bad = "XDF:";
    io::detail::append_varlen(bad, 18);
    io::detail::append_le(bad, std::uint16_t{5});
    bad.append(xdf_boundary_uuid.begin(), xdf_boundary_uuid.end());
    CHECK(read_all(bad).error.find("first chunk") != std::string::npos);
  }
}

TEST_CASE("the XML subset: entities, CDATA, comments; hostile nesting refused", "[xdf][xml]") {
  const auto parse = [](const std::string& text) { return io::detail::XmlParser(text, "x", 100).parse(); };
  const auto root = parse(
      "<?xml version=\"1.0\"?><!-- c --><info a='1' b=\"2\"><name>&lt;a&amp;b&gt; &#233;&#x41;</name>"
      "<desc><![CDATA[<raw>]]></desc><empty/></info>");
  CHECK(root.name == "info");
  CHECK(root.child_text("name") == std::optional<std::string_view>("<a&b> \xc3\xa9"
                                                                   "A"));
  CHECK(root.child_text("desc") == std::optional<std::string_view>("<raw>"));
  CHECK(root.child("empty") != nullptr);
  std::string deep;
  for (int i = 0; i < 100; ++i) deep += "<a>";
  CHECK_THROWS_AS(parse(deep), InputError);
  CHECK_THROWS_AS(parse("<a></b>"), InputError);
  CHECK_THROWS_AS(parse("<a>&bogus;</a>"), InputError);
  CHECK_THROWS_AS(parse("<!DOCTYPE x [<!ENTITY e \"e\">]><a/>"), InputError);
  CHECK_THROWS_AS(parse("<a/><b/>"), InputError);
  CHECK_THROWS_AS(parse("<a>&#0;</a>"), InputError);
  try {
    parse("<a><b></a>");
    FAIL("no error");
  } catch (const InputError& e) {
    CHECK(e.position().byte_offset == std::uint64_t{106});
  }
}

TEST_CASE("the reader streams a long file in bounded memory", "[xdf]") {
  const std::string path = temp_path("long.xdf");
  XdfWriterOptions options;
  options.max_chunk_bytes = 16 << 10;
  options.fsync_interval = std::chrono::nanoseconds(-1);
  std::uint64_t written = 0;
  {
    XdfWriter writer(path, options);
    XdfStreamInfo info;
    info.name = "long";
    info.channel_count = 5;
    const auto id = writer.add_stream(info);
    std::vector<double> v(5);
    for (int i = 0; i < 200000; ++i) {  // an hour of one watch at 55 Hz
      v[0] = i;
      writer.push_sample(id, i * 0.018, v);
      ++written;
    }
    writer.close();
  }
  std::ifstream in(path, std::ios::binary);
  XdfReaderLimits limits;
  limits.max_chunk_bytes = 64 << 10;  // far below the file size: reading cannot load it whole
  XdfReader reader(in, path, limits);
  std::uint64_t read = 0;
  bool in_order = true;
  while (const XdfChunk* c = reader.next())
    if (c->tag == XdfTag::samples) {
      for (std::size_t i = 0; i < c->sample_count; ++i)
        in_order = in_order && c->values[i * 5] == static_cast<double>(read + i);
      read += c->sample_count;
    }
  CHECK(reader.end() == XdfEnd::clean);
  CHECK(read == written);
  CHECK(in_order);
  CHECK(reader.file_size() > 10 * limits.max_chunk_bytes);
  std::filesystem::remove(path);
}
