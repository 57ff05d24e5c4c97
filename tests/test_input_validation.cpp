// Issue 22: the checks every reader shares (io/validate.hpp), the event
// fields (pipeline/session_events.hpp), and the bounds that do not depend on
// a cap: a resampler gap in O(1) memory, nearest neighbours on duplicates,
// the receiver's admission of new sensors. The command-line behaviour is in
// cli/hostile.sh.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <presentpostures/adapters/udp_receiver.hpp>
#include <presentpostures/adapters/udp_sender.hpp>
#include <presentpostures/io/session_log.hpp>
#include <presentpostures/io/validate.hpp>
#include <presentpostures/metrics.hpp>
#include <presentpostures/pipeline/session_events.hpp>
#include <presentpostures/resample.hpp>
#include <random>
#include <string>
#include <vector>

using namespace presentpostures;
using namespace std::chrono_literals;

namespace {

const InputPosition here{"test", 3, 4, std::nullopt};

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("positions: finite and within +-1e6 m, refused with the position", "[validate]") {
  CHECK(io::check_position_m(1e6, here, "x") == 1e6);
  CHECK(io::check_position_m(-1e6, here, "x") == -1e6);
  CHECK(io::check_position_m(-0.0, here, "x") == 0.0);
  for (const double bad :
       {1e6 * (1 + 1e-15), -1.000001e6, 1e200, std::nan(""), std::numeric_limits<double>::infinity()}) {
    INFO(bad);
    const std::string message = message_of([&] { io::check_position_m(bad, here, "Head.x"); });
    CHECK(message.rfind("test:3:4: Head.x: position ", 0) == 0);
  }
  // Within the limit no squared distance overflows, even in float.
  const float far = static_cast<float>(io::InputLimits::max_position_m);
  CHECK(std::isfinite((2 * far) * (2 * far) * 3));
}

TEST_CASE("quaternions: finite, norm within 0.1 of 1 (scaled), zero only where allowed", "[validate]") {
  CHECK_NOTHROW(io::check_quaternion(1, 0, 0, 0, here, "q", false));
  CHECK_NOTHROW(io::check_quaternion(0.5, 0.5, 0.5, 0.5, here, "q", false));
  CHECK_NOTHROW(io::check_quaternion(1.09, 0, 0, 0, here, "q", false));
  CHECK_NOTHROW(io::check_quaternion(0, 0, 0, 0, here, "q", true));
  CHECK_THROWS_AS(io::check_quaternion(0, 0, 0, 0, here, "q", false), InputError);
  CHECK_THROWS_AS(io::check_quaternion(1.11, 0, 0, 0, here, "q", false), InputError);
  CHECK_THROWS_AS(io::check_quaternion(std::nan(""), 0, 0, 0, here, "q", true), InputError);
  // The norm of a huge quaternion is computed, not overflowed to inf.
  const std::string huge = message_of([] { io::check_quaternion(1e300, 1e300, 0, 0, here, "q", false); });
  CHECK(huge.find("quaternion norm 1.4142135623730952e+300 is not within 0.1 of 1") != std::string::npos);
  const std::string tiny = message_of([] { io::check_quaternion(1e-320, 0, 0, 0, here, "q", false); });
  CHECK(tiny.find("quaternion norm 1e-320 is not within 0.1 of 1") != std::string::npos);
}

TEST_CASE("quaternion_norm: scaled by a power of two, the plain norm where that cannot overflow",
          "[validate]") {
  std::mt19937 rng(22);
  std::uniform_real_distribution<float> u(-1, 1);
  std::uniform_int_distribution<int> exponent(-140, 120);
  for (int i = 0; i < 100000; ++i) {
    // float32 components of any magnitude (the wire's): bit for bit the packet parser's norm.
    const int e = i % 2 == 0 ? 0 : exponent(rng);
    const std::array<float, 4> q{std::ldexp(u(rng), e), std::ldexp(u(rng), e), u(rng), std::ldexp(u(rng), e)};
    const auto parsed = adapters::validate_smartwatch_packet({0, 0, q[0], q[1], q[2], q[3]});
    if (!parsed.sample) continue;  // zero
    const double norm = io::quaternion_norm(q[0], q[1], q[2], q[3]);
    REQUIRE(norm == parsed.sample->wire_norm);
  }
  // Doubles beyond float: against long double (x86's 64-bit mantissa and 15-bit exponent).
  for (const double scale : {1e-300, 1e-200, 1.0, 1e200, 1e307}) {
    const long double ref = std::sqrt(3.0L) * static_cast<long double>(scale);
    const double norm = io::quaternion_norm(scale, -scale, 0, scale);
    CHECK(std::fabs(static_cast<long double>(norm) - ref) <= 4e-16L * ref);
  }
  CHECK(io::quaternion_norm(0, 0, 0, 0) == 0);
  CHECK(io::quaternion_norm(0, -0.0, 0, 5e-324) == 5e-324);
}

TEST_CASE("float data quaternions: within 1e-3 of unit, the packet parser's off_unit bound", "[validate]") {
  constexpr double tolerance = io::InputLimits::float_quaternion_norm_tolerance;
  CHECK(static_cast<float>(tolerance) == Tolerance<float>::unit_norm);
  CHECK(io::is_unit_quaternion(1, 0, 0, 0, tolerance));
  CHECK(io::is_unit_quaternion(1.0009765625, 0, 0, 0, tolerance));  // float32 1 + 2^-10
  CHECK_FALSE(io::is_unit_quaternion(1.001953125, 0, 0, 0, tolerance));
  CHECK_FALSE(io::is_unit_quaternion(0.998, 0, 0, 0, tolerance));
  CHECK_FALSE(io::is_unit_quaternion(0, 0, 0, 0, tolerance));
  CHECK_FALSE(io::is_unit_quaternion(1, std::nan(""), 0, 0, tolerance));
  CHECK_FALSE(io::is_unit_quaternion(std::numeric_limits<double>::infinity(), 0, 0, 0, tolerance));
  // Every float within (1 +- tolerance) of unit, 5-digit text of a rotation, is accepted.
  CHECK(io::is_unit_quaternion(0.70711f, 0, 0, 0.70711f, tolerance));
  const std::string message =
      message_of([&] { io::check_quaternion(0, 2, 0, 0, here, "watch sample 3", false, tolerance); });
  CHECK(message == "test:3:4: watch sample 3: quaternion norm 2 is not within 0.001 of 1");
  // A packet the parser does not flag off_unit is accepted: the two bounds agree to float rounding.
  std::mt19937 rng(23);
  std::uniform_real_distribution<float> u(-1, 1);
  std::uniform_real_distribution<double> stretch(1 - 2e-3, 1 + 2e-3);
  int flagged = 0;
  for (int i = 0; i < 100000; ++i) {
    const std::array<double, 4> d{u(rng), u(rng), u(rng), u(rng)};
    const double n = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + d[3] * d[3]), k = stretch(rng) / n;
    const std::array<float, 4> q{static_cast<float>(d[0] * k), static_cast<float>(d[1] * k),
                                 static_cast<float>(d[2] * k), static_cast<float>(d[3] * k)};
    const auto parsed = adapters::validate_smartwatch_packet({0, 0, q[0], q[1], q[2], q[3]});
    REQUIRE(parsed.sample);
    const bool unit = io::is_unit_quaternion(q[0], q[1], q[2], q[3], tolerance);
    flagged += parsed.sample->off_unit ? 1 : 0;
    // The parser's bound is double(1e-3f), 4.7e-11 wider: only norms in between may differ.
    if (unit == parsed.sample->off_unit)
      CHECK(std::fabs(std::fabs(parsed.sample->wire_norm - 1) - 1e-3) < 1e-10);
  }
  CHECK(flagged > 40000);  // both sides of the bound were drawn
  CHECK(flagged < 60000);
}

TEST_CASE("session logs: a watch sample not unit within 1e-3 is refused with its chunk and sample",
          "[validate][session_log]") {
  const std::string path =
      (std::filesystem::temp_directory_path() / ("pp_watch_norm_" + std::to_string(::getpid()) + ".xdf"))
          .string();
  const auto read_all = [&](float scale) {
    {
      io::SessionLogWriter writer(path, "test clock");
      io::WatchSample sample;
      sample.timestamp_ms = 10;
      writer.write_watch("10.0.0.1", 3, sample);
      sample.receive_time = Nanoseconds(20'000'000);
      sample.timestamp_ms = 30;
      sample.wxyz = {0, 0, scale, 0};
      writer.write_watch("10.0.0.1", 3, sample);
      writer.close();
    }
    std::ifstream in(path, std::ios::binary);
    io::SessionLogReader reader(in, path);
    return message_of([&] {
      while (reader.next()) {
      }
    });
  };
  CHECK(read_all(1).empty());
  CHECK(read_all(1.0009765625f).empty());
  const std::string message = read_all(1.001953125f);
  INFO(message);
  CHECK(message.rfind(path + " (byte ", 0) == 0);
  CHECK(message.find("): watch sample 1 of the chunk (10.0.0.1-3): quaternion norm 1.001953125 is not within "
                     "0.001 of 1") != std::string::npos);
  CHECK(read_all(std::nanf("")).find("watch sample 1 of the chunk (10.0.0.1-3): quaternion is not finite") !=
        std::string::npos);
  std::filesystem::remove(path);
}

TEST_CASE("times, frame periods, counts, durations", "[validate]") {
  CHECK(io::check_time_s(1e9, here, "t") == Nanoseconds(1'000'000'000'000'000'000));
  CHECK(io::check_time_s(-2.5, here, "t") == Nanoseconds(-2'500'000'000));
  for (const double bad : {1e9 + 1, 9.3e9, std::nan(""), -std::numeric_limits<double>::infinity()})
    CHECK_THROWS_AS(io::check_time_s(bad, here, "t"), InputError);
  CHECK(io::check_frame_ms(10, here, "f") == 10ms);
  CHECK(io::check_frame_ms(0.1, here, "f") == 100us);
  CHECK(io::check_frame_ms(10000, here, "f") == 10s);
  for (const double bad : {0.0, 0.001, 0.0999, 10000.1, -10.0, std::nan("")})
    CHECK_THROWS_AS(io::check_frame_ms(bad, here, "f"), InputError);
  CHECK_THROWS_AS(io::check_frame(Nanoseconds(99'999), here, "f"), InputError);
  CHECK(io::check_count(5, 5, here, "n") == 5);
  CHECK(message_of([] { io::check_count(6, 5, here, "frames"); }) ==
        "test:3:4: frames: 6 is more than the limit of 5");
  CHECK(io::check_duration_s(3.2e7, here, "d") == 3.2e7);
  for (const double bad : {0.0, -1.0, 3.3e7, 9.3e9, std::nan("")})
    CHECK_THROWS_AS(io::check_duration_s(bad, here, "d"), InputError);
}

TEST_CASE("UTF-8: RFC 3629's invalid forms are found at their byte", "[validate]") {
  CHECK(io::invalid_utf8_offset("plain ASCII") == std::string_view::npos);
  CHECK(io::invalid_utf8_offset("\xC3\xA9t\xC3\xA9 \xE2\x82\xAC \xF0\x9F\x98\x80") == std::string_view::npos);
  CHECK(io::invalid_utf8_offset("\xF4\x8F\xBF\xBF") == std::string_view::npos);  // U+10FFFF
  CHECK(io::invalid_utf8_offset("ab\xFF") == 2);                                 // never in UTF-8
  CHECK(io::invalid_utf8_offset("a\x80") == 1);                                  // lone continuation
  CHECK(io::invalid_utf8_offset("a\xC0\x80") == 1);                              // overlong NUL
  CHECK(io::invalid_utf8_offset("\xE0\x80\xAF") == 0);                           // overlong '/'
  CHECK(io::invalid_utf8_offset("\xED\xA0\x80") == 0);                           // surrogate U+D800
  CHECK(io::invalid_utf8_offset("\xF4\x90\x80\x80") == 0);                       // U+110000
  CHECK(io::invalid_utf8_offset("ok\xE2\x82") == 2);                             // truncated
  CHECK_THROWS_AS(io::check_utf8("\xFF", here, "event"), InputError);
}

TEST_CASE("messages quote at most 80 bytes, control bytes escaped", "[validate]") {
  CHECK(io::printable_excerpt("abc") == "abc");
  CHECK(io::printable_excerpt(std::string("a\x01\x1b\xff", 4)) == "a\\x01\\x1B\\xFF");
  const std::string long_field(10'000'000, '7');
  CHECK(io::printable_excerpt(long_field) == std::string(80, '7') + "... (10000000 bytes)");
}

namespace {

io::SessionEvent event(const std::string& json) { return {Nanoseconds(1'500'000'000), json}; }

std::string event_error(const std::string& json) {
  pipeline::SessionEvents events;
  events.count = 1;  // the second event of the session
  return message_of([&] { pipeline::detail::read_event(events, event(json), "s.xdf"); });
}

}  // namespace

TEST_CASE("event fields of the wrong type or range name the event and the field", "[events]") {
  CHECK(event_error(R"({"event":7})") == "s.xdf: event 2 (at 1.5 s), field 'event': not a string");
  CHECK(event_error(R"({"event":"bone_assignment","dominant":1})") ==
        "s.xdf: event 2 (at 1.5 s), field 'dominant': not a string");
  CHECK(event_error(R"({"event":"bone_assignment","dominant":"middle"})").find("field 'dominant'") !=
        std::string::npos);
  CHECK(event_error(R"({"event":"bone_assignment","assignments":[{"role":3,"sensor":"a"}]})") ==
        "s.xdf: event 2 (at 1.5 s), field 'role': not a string");
  CHECK(event_error(R"({"event":"bone_assignment","assignments":[5]})").find("not an object") !=
        std::string::npos);
  CHECK(event_error(R"({"event":"bone_assignment","assignments":{}})").find("not an array") !=
        std::string::npos);
  CHECK(event_error(R"({"event":"shape","id":4,"begin_s":0,"end_s":1})") ==
        "s.xdf: event 2 (at 1.5 s), field 'id': not a string");
  CHECK(event_error(R"({"event":"shape","id":"large_circle","begin_s":"0","end_s":1})")
            .find("field 'begin_s'") != std::string::npos);
  CHECK(event_error(R"({"event":"shape","id":"large_circle","begin_s":0,"end_s":1e300})") ==
        "s.xdf: event 2, field 'end_s': time: time 1e+300 s is not finite or beyond +-1e9 s");
  CHECK(event_error(R"({"event":"board","world_q_board_wxyz":[1,0,0,0],"world_p_board":"0,0,0"})") ==
        "s.xdf: event 2 (at 1.5 s), field 'world_p_board': not an array of 3 numbers (metres)");
  CHECK(event_error(R"({"event":"board","world_q_board_wxyz":[1,0,0,0],"world_p_board":[1e308,0,0]})")
            .find("s.xdf: event 2, field 'world_p_board': coordinate: position 1e+308 m") == 0);
  CHECK(event_error(R"({"event":"board","world_q_board_wxyz":[2,0,0,0],"world_p_board":[0,0,0]})")
            .find("field 'world_q_board_wxyz': quaternion: quaternion norm 2") != std::string::npos);
  CHECK(event_error(
            R"({"event":"board","world_q_board_wxyz":[1,0,0,0],"world_p_board":[0,0,0],"pattern":1})") ==
        "s.xdf: event 2 (at 1.5 s), field 'pattern': not a string");
  CHECK(event_error(R"({"event":"session","frame_ms":0.001})") ==
        "s.xdf: event 2, field 'frame_ms': frame_ms: frame period 0.001 ms is not within [0.1, 10000] ms");
  CHECK(event_error(R"({"event":"session","frame_ms":"10"})").find("field 'frame_ms': not a finite number") !=
        std::string::npos);
  CHECK(event_error("[1,2]") == "s.xdf: event 2 (at 1.5 s): not a JSON object");
  CHECK(event_error("{\"event\":\"x\xFF\"}") == "s.xdf: event 2 (at 1.5 s): not a JSON object");

  // Valid events still read.
  pipeline::SessionEvents events;
  pipeline::detail::read_event(events, event(R"({"event":"session","frame_ms":10})"), "s.xdf");
  pipeline::detail::read_event(
      events,
      event(
          R"({"event":"bone_assignment","dominant":"left","assignments":[{"role":"arm_watch","sensor":"a-0"}]})"),
      "s.xdf");
  pipeline::detail::read_event(
      events,
      event(R"({"event":"board","world_q_board_wxyz":[1,0,0,0],"world_p_board":[0,1,2],"pattern":"paper"})"),
      "s.xdf");
  CHECK(events.frame_ms == 10.0);
  CHECK(events.dominant == kinect_v2::Side::left);
  CHECK(events.roles.at("a-0") == OrientationSource::arm_watch);
  REQUIRE(events.board);
  CHECK(events.board->world_p_board == Eigen::Vector3d(0, 1, 2));
  CHECK(events.pattern);
  CHECK(events.count == 3);
}

TEST_CASE("a board's own shapes: any number, size and place, Table I by id", "[events][board]") {
  // Seven shapes (the paper had four ids): the paper's large rectangle
  // moved and enlarged, and six of the board's own names, listed out of
  // the paper's order, from 1 cm to 3 m, anywhere on the board.
  struct Listed {
    const char* id;
    const char* kind;
    double size, x, y;
  };
  const Listed listed[] = {
      {"title_frame", "rectangle", 3.0, 0.0, 2.0},     {"logo", "circle", 0.01, -4.0, -1.5},
      {"large_rectangle", "rectangle", 1.5, 6.0, 0.5}, {"ring_2", "circle", 2.0, -2.5, 3.5},
      {"tick", "rectangle", 0.02, 9.0, -3.0},          {"ring_1", "circle", 0.5, 1.0, -1.0},
      {"panel", "rectangle", 0.75, -7.0, 0.0}};
  nlohmann::json shapes = nlohmann::json::array();
  for (const Listed& l : listed)
    shapes.push_back({{"id", l.id}, {"kind", l.kind}, {"size_m", l.size}, {"board_centre", {l.x, l.y}}});
  pipeline::SessionEvents events;
  const auto read = [&](const nlohmann::json& e) {
    pipeline::detail::read_event(events, event(e.dump()), "s.xdf");
  };
  read({{"event", "board"},
        {"world_q_board_wxyz", {std::cos(0.3), 0, std::sin(0.3), 0}},
        {"world_p_board", {0.5, 1.0, 2.0}},
        {"shapes", shapes}});
  CHECK(events.problems.empty());
  REQUIRE(events.board);
  REQUIRE(events.pattern);
  REQUIRE(events.pattern->shapes.size() == std::size(listed));
  for (std::size_t i = 0; i < std::size(listed); ++i) {
    const auto& shape = events.pattern->shapes[i];
    CHECK(events.shape_name(shape.id) == listed[i].id);
    CHECK(&events.pattern->shape(shape.id) == &shape);  // found by id, not by the paper's index
    CHECK(shape.size == listed[i].size);
    CHECK(shape.board_centre == Eigen::Vector2d(listed[i].x, listed[i].y));
    // Every outline point on the outline: a square's half side (max norm) or a circle's radius.
    double worst = 0;
    for (const auto& p : shape.board_points) {
      const Eigen::Vector2d d = p - shape.board_centre;
      const double r = shape.kind == ShapeKind::circle ? d.norm() : d.cwiseAbs().maxCoeff();
      worst = std::max(worst, std::abs(r - shape.size / 2));
    }
    CHECK(worst < 1e-9);
    CHECK(shape.board_points.size() >= 20);
  }
  CHECK(events.pattern->shapes[2].id == BoardShapeId::large_rectangle);  // a paper name keeps its id
  CHECK(static_cast<std::size_t>(events.pattern->shapes[0].id) >= board_shape_count);

  // Shape windows by name, one per listed shape (10 s apart), and one of a shape the board does not list.
  for (std::size_t i = 0; i < std::size(listed); ++i)
    read({{"event", "shape"},
          {"id", listed[i].id},
          {"begin_s", 10.0 * double(i)},
          {"end_s", 10.0 * double(i) + 5}});
  read({{"event", "shape"}, {"id", "not_on_the_board"}, {"begin_s", 100}, {"end_s", 101}});
  REQUIRE(events.shape_windows.size() == std::size(listed) + 1);
  const BoardShapeId unlisted = events.shape_windows.back().shape;
  CHECK(events.shape_name(unlisted) == "not_on_the_board");
  CHECK(std::none_of(events.pattern->shapes.begin(), events.pattern->shapes.end(),
                     [&](const auto& s) { return s.id == unlisted; }));
  events.shape_windows.pop_back();

  // A trace drawn on each outline in its window, 3 cm off the board: fit and
  // coverage 0 in the plane for every shape; a mix-up of ids would not be.
  std::vector<Nanoseconds> times;
  std::vector<Eigen::Vector3d> trace;
  for (std::size_t i = 0; i < std::size(listed); ++i) {
    const auto& points = events.pattern->shapes[i].board_points;
    for (std::size_t k = 0; k < points.size(); ++k) {
      times.push_back(std::chrono::seconds(10 * static_cast<long>(i)) +
                      std::chrono::microseconds(static_cast<long>(4'000'000 * k / points.size())));
      trace.push_back(events.board->world_from_board(points[k]) +
                      0.03 * (events.board->world_q_board * Eigen::Vector3d::UnitZ()));
    }
  }
  const auto metrics =
      board_metrics_by_windows(times, trace, *events.board, *events.pattern, events.shape_windows);
  REQUIRE(metrics.shapes.size() == std::size(listed));
  CHECK(metrics.unassigned_points == 0);
  for (const auto& entry : metrics.shapes) {
    REQUIRE(entry.metrics);
    CHECK(entry.trace_points == events.pattern->shape(entry.shape).board_points.size());
    CHECK(entry.metrics->shape_fit.max < 1e-9);
    CHECK(entry.metrics->shape_coverage.max < 1e-9);
  }

  // Past the caps, entries are reported and left out, never thrown or silently dropped.
  nlohmann::json many = nlohmann::json::array();
  for (std::size_t i = 0; i < pipeline::SessionEvents::max_board_shapes + 5; ++i)
    many.push_back(
        {{"id", "s" + std::to_string(i)}, {"kind", "circle"}, {"size_m", 0.01}, {"board_centre", {0, 0}}});
  // A board at the world origin listing `board_shapes`, read as the replay reads it.
  const auto board_listing = [](const nlohmann::json& board_shapes) {
    pipeline::SessionEvents board_events;
    pipeline::detail::read_event(board_events,
                                 event(nlohmann::json{{"event", "board"},
                                                      {"world_q_board_wxyz", {1, 0, 0, 0}},
                                                      {"world_p_board", {0, 0, 0}},
                                                      {"shapes", board_shapes}}
                                           .dump()),
                                 "s.xdf");
    return board_events;
  };
  const pipeline::SessionEvents crowded = board_listing(many);
  REQUIRE(crowded.pattern);
  CHECK(crowded.pattern->shapes.size() == pipeline::SessionEvents::max_board_shapes);
  CHECK(crowded.problems.size() == 5);
  nlohmann::json huge = nlohmann::json::array();
  for (int i = 0; i < 30; ++i)  // 100 m squares: 100000 points each
    huge.push_back({{"id", "wall" + std::to_string(i)},
                    {"kind", "rectangle"},
                    {"size_m", 100},
                    {"board_centre", {0, 0}}});
  const pipeline::SessionEvents walls = board_listing(huge);
  REQUIRE(walls.pattern);
  std::size_t points = 0;
  for (const auto& shape : walls.pattern->shapes) points += shape.board_points.size();
  CHECK(points <= pipeline::SessionEvents::max_board_points);
  CHECK(walls.pattern->shapes.size() + walls.problems.size() == 30);
  CHECK_FALSE(walls.problems.empty());
}

TEST_CASE("a gap of 1e6 frames costs O(1) memory and its frames equal the batch resampler's", "[resample]") {
  const Quaterniond a = Quaterniond::Identity();
  const Quaterniond b(Eigen::AngleAxisd(1.0, Eigen::Vector3d::UnitZ()));
  StreamingResamplerd streaming(FrameGrid(Nanoseconds(0), 1ms), 1, {GapPolicy{}, 0, 64});
  streaming.push(0, Nanoseconds(0), a);
  streaming.push(0, 1'000s, b);  // 1e6 frames later
  CHECK(streaming.pending_frames() <= 65);
  Frame<double> frame;
  std::int64_t pulled = 0;
  std::size_t most_pending = 0;
  while (streaming.pull(frame)) {
    most_pending = std::max(most_pending, streaming.pending_frames());
    if (frame.index % 99'991 == 0) {
      const double s = static_cast<double>(frame.index) / 1e6;
      CHECK(angular_distance(frame.q[0], slerp(a, b, s)) < 1e-12);
    }
    ++pulled;
  }
  CHECK(pulled == 1'000'000);  // every frame before the last sample (0 .. 1e6 - 1)
  CHECK(most_pending <= 65);
  streaming.close_all();
  REQUIRE(streaming.pull(frame));
  CHECK(frame.index == 1'000'000);
  CHECK(angular_distance(frame.q[0], b) < 1e-12);
  CHECK_FALSE(streaming.pull(frame));
}

TEST_CASE("spans: streaming equals batch with random gaps, small pending bounds, any push order",
          "[resample]") {
  std::mt19937 rng(22);
  std::uniform_int_distribution<std::int64_t> step(1, 400);
  std::uniform_real_distribution<double> angle(-3, 3);
  // The raw samples go to the streaming resampler as the series got them (the series
  // normalises them; normalising twice would change the last bits).
  std::vector<OrientationSeriesd> channels(3);
  std::vector<std::vector<std::pair<Nanoseconds, Quaterniond>>> raw(3);
  for (std::size_t c = 0; c < channels.size(); ++c) {
    std::int64_t t = step(rng);
    for (int i = 0; i < 60; ++i, t += step(rng) * (i % 13 == 0 ? 50 : 1)) {
      const Quaterniond q(
          Eigen::AngleAxisd(angle(rng), Eigen::Vector3d(angle(rng), 1, angle(rng)).normalized()));
      raw[c].emplace_back(std::chrono::milliseconds(t), q);
      channels[c].push(std::chrono::milliseconds(t), q);
    }
  }
  const FrameGrid grid(Nanoseconds(0), 7ms);
  const GapPolicy gap = GapPolicy::invalid_beyond(2s);
  const auto check_equal = [&](const std::vector<OrientationSeriesd>& series,
                               const std::vector<Frame<double>>& frames) {
    const auto batch = resample(grid, series, 0, gap);
    REQUIRE(frames.size() == batch.frame_count);
    for (std::size_t k = 0; k < frames.size(); ++k)
      for (std::size_t c = 0; c < series.size(); ++c) {
        CHECK(frames[k].status[c] == batch.status_at(k, c));
        if (frames[k].status[c] == FrameStatus::valid)
          CHECK(frames[k].q[c].coeffs() == batch.at(k, c).coeffs());
      }
  };
  Frame<double> frame;
  SECTION("one channel, 4 pending frames: spans of up to 2,800 frames written as pull() reaches them") {
    const std::vector<OrientationSeriesd> one{channels[0]};
    StreamingResamplerd streaming(grid, 1, {gap, 0, 4});
    std::vector<Frame<double>> frames;
    for (const auto& [t, q] : raw[0]) {
      streaming.push(0, t, q);
      CHECK(streaming.pending_frames() <= 5);
      while (streaming.pull(frame)) frames.push_back(frame);
    }
    streaming.close_all();
    while (streaming.pull(frame)) frames.push_back(frame);
    check_equal(one, frames);
  }
  SECTION("three channels, each pushed whole in turn (the others lag by the whole session)") {
    StreamingResamplerd streaming(grid, channels.size(), {gap, 0, 1 << 20});
    std::vector<Frame<double>> frames;
    for (std::size_t c = 0; c < channels.size(); ++c) {
      for (const auto& [t, q] : raw[c]) streaming.push(c, t, q);
      streaming.close(c);
      while (streaming.pull(frame)) frames.push_back(frame);
    }
    check_equal(channels, frames);
    CHECK(streaming.missing_frames() == 0);
  }
}

TEST_CASE("nearest neighbours on 40,000 duplicates: exact against brute force", "[metrics]") {
  PointSet2d points(40000, Point2<double>(0.25, -1));
  points.emplace_back(3, 4);
  points.emplace_back(0.25, -1);
  const NearestNeighbourIndex2d index(points);
  CHECK(index.size() == points.size());
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> u(-5, 5);
  for (int q = 0; q < 200; ++q) {
    const Point2<double> query = q == 0 ? Point2<double>(0.25, -1) : Point2<double>(u(rng), u(rng));
    double best = std::numeric_limits<double>::infinity();
    for (const auto& p : points) best = std::min(best, (p - query).squaredNorm());
    const auto nearest = index.nearest(query);
    CHECK(nearest.squared_distance == best);
    CHECK((points[nearest.index] - query).squaredNorm() == best);
  }
  const auto metrics = shape_metrics(points, points);
  REQUIRE(metrics);
  CHECK(metrics->shape_fit.max == 0);
  CHECK(metrics->shape_coverage.max == 0);
}

namespace {

constexpr std::uint32_t loopback = 0x7F000001u;

template <class OnPacket>
void receive_until(adapters::UdpReceiver& receiver, std::uint64_t expected, OnPacket&& on_packet) {
  Nanoseconds last = presentpostures::detail::steady_now();
  while (receiver.counters().datagrams < expected &&
         presentpostures::detail::steady_now() - last < std::chrono::seconds(10))
    if (receiver.poll_once(on_packet) > 0) last = presentpostures::detail::steady_now();
}

}  // namespace

TEST_CASE("admission: random valid-looking datagrams cannot take the sensor slots; a watch loses nothing",
          "[udp_receiver]") {
  adapters::UdpReceiverOptions options;
  options.bind_address = "127.0.0.1";
  options.port = 0;
  options.receive_buffer_bytes = 16 << 20;
  options.poll_timeout = 20ms;
  options.max_sensors = 4;
  adapters::UdpReceiver receiver(options);
  adapters::UdpSender sender({loopback, receiver.port()});
  std::mt19937 rng(24);
  std::vector<adapters::SmartwatchPacket> packets;
  // 1000 random sensors, one packet each (random ids and timestamps, unit quaternions), interleaved
  // with one real watch: 50 packets 20 ms apart.
  for (std::uint32_t i = 0; i < 1000; ++i) {
    packets.push_back({static_cast<std::uint32_t>(rng()), static_cast<std::uint32_t>(rng()), 1, 0, 0, 0});
    if (i % 20 == 0) packets.push_back({7, 1000 + 20 * (i / 20), 0, 1, 0, 0});
  }
  // A sender whose timestamps stand still, and one off the unit sphere: never admitted.
  for (int i = 0; i < 10; ++i) packets.push_back({8, 5, 1, 0, 0, 0});
  for (std::uint32_t i = 0; i < 10; ++i) packets.push_back({9, 10 * i, 3, 0, 0, 0});
  sender.send(packets.data(), packets.size());
  std::vector<std::uint32_t> watch_timestamps;
  receive_until(receiver, packets.size(), [&](const adapters::ReceivedPacket& packet) {
    CHECK(packet.sample.packet.sensor_id == 7);
    watch_timestamps.push_back(packet.sample.packet.timestamp_ms);
  });
  const auto& counters = receiver.counters();
  REQUIRE(counters.datagrams == packets.size());
  CHECK(receiver.sensors().size() == 1);
  CHECK(watch_timestamps.size() == 50);  // the held packets were handed on, in order
  for (std::size_t i = 0; i < watch_timestamps.size(); ++i) CHECK(watch_timestamps[i] == 1000 + 20 * i);
  CHECK(counters.accepted == 50);
  CHECK(counters.held <= options.max_candidates * (options.admission_packets - 1));
  CHECK(counters.accepted + counters.rejected_total() + counters.held == counters.datagrams);
  CHECK(counters.rejected_count(adapters::ReceiveRejection::not_admitted) > 900);
  CHECK(counters.rejected_count(adapters::ReceiveRejection::sensor_cap_reached) == 0);
}
