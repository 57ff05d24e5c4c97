// Session log (io/session_log.hpp): a synthetic session (watches, Kinect
// bodies, events) read back identically by our reader and by libxdf; exact
// time conversion; a recorder process killed with SIGKILL loses nothing
// older than 100 ms.

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>
#include <xdf.h>

#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <presentpostures/io/session_log.hpp>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

using namespace presentpostures;
using namespace presentpostures::io;

namespace {

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          ("pp_test_session_" + std::to_string(::getpid()) + "_" + name))
      .string();
}

struct WatchRow {
  std::string source;
  std::uint32_t sensor_id;
  WatchSample sample;
};

struct Session {
  std::vector<WatchRow> watch;
  std::vector<KinectBodySample> bodies;
  std::vector<SessionEvent> events;
};

Session synthetic_session(std::uint32_t seed) {
  Session s;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Nanoseconds start(std::int64_t{3} * 86400 * 1000000000 + 123456789);  // 3 days of uptime
  s.events.push_back({start, R"({"event":"session_start","settings":{"frame_time_ms":10}})"});
  for (int i = 0; i < 3000; ++i) {
    const Nanoseconds t = start + Nanoseconds(std::int64_t{i} * 6666667 + (i % 13) * 1001);
    const int watch = i % 3;
    WatchRow row{watch == 2 ? "192.168.0.106" : "192.168.0.105", static_cast<std::uint32_t>(watch), {}};
    row.sample.receive_time = t;
    row.sample.timestamp_ms =
        static_cast<std::uint32_t>(4294967000u + static_cast<std::uint32_t>(i / 3) * 20u);  // wraps
    // Unit to float rounding, as watches send them: the reader refuses a norm more than 1e-3 from 1.
    const std::array<double, 4> watch_q{u(rng), u(rng), u(rng), u(rng)};
    const double watch_norm = std::sqrt(watch_q[0] * watch_q[0] + watch_q[1] * watch_q[1] +
                                        watch_q[2] * watch_q[2] + watch_q[3] * watch_q[3]);
    for (std::size_t k = 0; k < 4; ++k) row.sample.wxyz[k] = static_cast<float>(watch_q[k] / watch_norm);
    // Float values whose bits must survive: the smallest subnormal, negative zero.
    if (i == 30) row.sample.wxyz = {std::numeric_limits<float>::denorm_min(), -0.0f, 1e-30f, 1.0f};
    s.watch.push_back(row);
    if (i % 5 == 0) {
      for (std::uint64_t body = 0; body < 2; ++body) {
        KinectBodySample b;
        b.receive_time = t + Nanoseconds(500);
        b.relative_time_ticks = 1234567890123 + i * 66666;
        b.tracking_id = 72057594037931468ull + body;  // above 2^53: split in two channels
        for (std::size_t j = 0; j < 25; ++j) {
          auto& joint = b.joints[j];
          joint.position_m = {u(rng), u(rng), 1.5 + u(rng)};
          // Unit, as the SDK sends them: the reader refuses a norm more than 0.1 from 1.
          std::array<double, 4> q{u(rng), u(rng), u(rng), u(rng)};
          const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
          for (auto& c : q) c /= norm;
          joint.orientation_wxyz = q;
          joint.tracking_state = static_cast<std::uint8_t>((static_cast<std::size_t>(i) + j) % 3);
        }
        s.bodies.push_back(b);
      }
    }
    if (i % 1000 == 500)
      s.events.push_back(
          {t, R"({"event":"calibration_values","sensor":"192.168.0.105-0","text":"\u00e9 \"q\"\n"})"});
  }
  return s;
}

void write_session(const std::string& path, const Session& s) {
  SessionLogWriter writer(path, "test clock");
  std::size_t b = 0, e = 0;
  for (const auto& row : s.watch) {
    while (e < s.events.size() && s.events[e].time <= row.sample.receive_time) {
      writer.write_event(s.events[e].time, s.events[e].json);
      ++e;
    }
    writer.write_watch(row.source, row.sensor_id, row.sample);
    while (b < s.bodies.size() && s.bodies[b].receive_time <= row.sample.receive_time + Nanoseconds(500))
      writer.write_kinect(s.bodies[b++]);
  }
  for (; e < s.events.size(); ++e) writer.write_event(s.events[e].time, s.events[e].json);
  writer.close();
}

bool same_float_bits(float a, float b) { return std::memcmp(&a, &b, sizeof a) == 0; }

}  // namespace

TEST_CASE("receive times survive the double seconds of XDF exactly below 2^22 s", "[session_log]") {
  std::mt19937_64 rng(9);
  const std::int64_t limit = (std::int64_t{1} << 22) * 1000000000;
  for (int i = 0; i < 200000; ++i) {
    const Nanoseconds t(static_cast<std::int64_t>(rng() % static_cast<std::uint64_t>(2 * limit)) - limit);
    REQUIRE(from_xdf_seconds(to_xdf_seconds(t)) == t);
  }
  for (const std::int64_t edge :
       {limit - 1, -(limit - 1), std::int64_t{0}, std::int64_t{1}, std::int64_t{-1}})
    CHECK(from_xdf_seconds(to_xdf_seconds(Nanoseconds(edge))).count() == edge);
  // Far beyond the bound the round trip can miss by a nanosecond: find one.
  bool inexact_found = false;
  for (std::int64_t t = std::int64_t{1} << 60; t < (std::int64_t{1} << 60) + 64; ++t)
    inexact_found = inexact_found || from_xdf_seconds(to_xdf_seconds(Nanoseconds(t))).count() != t;
  CHECK(inexact_found);
}

TEST_CASE("inexact time stamps are counted in the stream footer, not lost silently", "[session_log]") {
  const std::string path = temp_path("inexact.xdf");
  {
    SessionLogWriter writer(path, "test clock");
    WatchSample sample;
    for (std::int64_t k = 0; k < 64; ++k) {
      sample.receive_time = Nanoseconds((std::int64_t{1} << 60) + k);
      writer.write_watch("10.0.0.1", 0, sample);
    }
    writer.close();
  }
  std::ifstream in(path, std::ios::binary);
  XdfReader reader(in, path);
  std::optional<std::string> inexact;
  while (const XdfChunk* c = reader.next())
    if (c->tag == XdfTag::stream_footer && c->stream->name == "watch 10.0.0.1-0")
      for (const auto& [key, value] : c->fields)
        if (key == "inexact_time_stamps") inexact = value;
  REQUIRE(inexact.has_value());
  CHECK(std::stoi(*inexact) > 0);
  std::filesystem::remove(path);
}

TEST_CASE("session streams with values our records cannot hold are refused with the chunk offset",
          "[session_log]") {
  const auto refused = [](double timestamp_ms, double w) {
    const std::string path = temp_path("foreign.xdf");
    {
      XdfWriter writer(path);
      XdfStreamInfo info;
      info.name = "forged watch";
      info.channel_count = watch_channel_count;
      info.desc = {{"presentpostures_stream", "watch"}, {"source", "10.0.0.1"}, {"sensor_id", "3"}};
      const auto id = writer.add_stream(info);
      const std::vector<double> values{timestamp_ms, w, 0, 0, 0};
      writer.push_sample(id, 1.0, values);
      writer.close();
    }
    std::ifstream in(path, std::ios::binary);
    SessionLogReader reader(in, path);
    bool threw = false;
    try {
      while (reader.next()) {
      }
    } catch (const InputError& e) {
      threw = e.position().byte_offset.has_value();
    }
    std::filesystem::remove(path);
    return threw;
  };
  CHECK_FALSE(refused(12, 1));
  CHECK(refused(12, 1e300));               // beyond float: not a wire value
  CHECK(refused(12, 0.1));                 // not exactly a float32
  CHECK(refused(12, 0.5));                 // not a rotation: norm 0.5
  CHECK(refused(12, 1.001953125));         // nor float32 1 + 2^-9 (1e-3 is the float data tolerance)
  CHECK_FALSE(refused(12, 1.0009765625));  // within it: float32 1 + 2^-10
  CHECK(refused(-1, 1));                   // timestamp_ms not a uint32
  CHECK(refused(4294967296.0, 1));
  CHECK(refused(1.5, 1));
}

TEST_CASE("a synthetic session reads back identically with our reader", "[session_log]") {
  const Session s = synthetic_session(1);
  const std::string path = temp_path("session.xdf");
  write_session(path, s);

  std::ifstream in(path, std::ios::binary);
  SessionLogReader reader(in, path);
  std::map<std::pair<std::string, std::uint32_t>, std::vector<WatchSample>> watch;
  std::vector<KinectBodySample> bodies;
  std::vector<SessionEvent> events;
  while (auto record = reader.next()) {
    if (const auto* w = std::get_if<WatchSample>(&record->data)) {
      REQUIRE(record->stream->kind == SessionStreamKind::watch);
      watch[{record->stream->source, record->stream->sensor_id}].push_back(*w);
    } else if (const auto* b = std::get_if<KinectBodySample>(&record->data)) {
      bodies.push_back(*b);
    } else {
      events.push_back(std::get<SessionEvent>(record->data));
    }
  }
  CHECK(reader.xdf().end() == XdfEnd::clean);
  CHECK(reader.streams().size() == 5);  // events, 3 watches, Kinect

  std::map<std::pair<std::string, std::uint32_t>, std::vector<WatchSample>> expected;
  for (const auto& row : s.watch) expected[{row.source, row.sensor_id}].push_back(row.sample);
  REQUIRE(watch.size() == expected.size());
  for (const auto& [key, samples] : expected) {
    const auto& got = watch.at(key);
    REQUIRE(got.size() == samples.size());
    for (std::size_t i = 0; i < samples.size(); ++i) {
      CHECK(got[i].receive_time == samples[i].receive_time);
      CHECK(got[i].timestamp_ms == samples[i].timestamp_ms);
      for (std::size_t k = 0; k < 4; ++k) CHECK(same_float_bits(got[i].wxyz[k], samples[i].wxyz[k]));
    }
  }
  REQUIRE(bodies.size() == s.bodies.size());
  for (std::size_t i = 0; i < bodies.size(); ++i) {
    CHECK(bodies[i].receive_time == s.bodies[i].receive_time);
    CHECK(bodies[i].relative_time_ticks == s.bodies[i].relative_time_ticks);
    CHECK(bodies[i].tracking_id == s.bodies[i].tracking_id);
    for (std::size_t j = 0; j < 25; ++j) {
      CHECK(bodies[i].joints[j].position_m == s.bodies[i].joints[j].position_m);
      CHECK(bodies[i].joints[j].orientation_wxyz == s.bodies[i].joints[j].orientation_wxyz);
      CHECK(bodies[i].joints[j].tracking_state == s.bodies[i].joints[j].tracking_state);
    }
  }
  REQUIRE(events.size() == s.events.size());
  for (std::size_t i = 0; i < events.size(); ++i) {
    CHECK(events[i].time == s.events[i].time);
    CHECK(events[i].json == s.events[i].json);
  }
  std::filesystem::remove(path);
}

TEST_CASE("libxdf reads the session: every watch, body and event sample", "[session_log][libxdf]") {
  const Session s = synthetic_session(2);
  const std::string path = temp_path("session_libxdf.xdf");
  write_session(path, s);
  Xdf x;
  REQUIRE(x.load_xdf(path) == 0);
  REQUIRE(x.streams.size() == 5);
  std::map<std::string, std::size_t> by_name;
  for (std::size_t i = 0; i < x.streams.size(); ++i) by_name[x.streams[i].info.name] = i;

  std::map<std::string, std::vector<WatchSample>> expected;
  for (const auto& row : s.watch)
    expected["watch " + row.source + "-" + std::to_string(row.sensor_id)].push_back(row.sample);
  for (const auto& [name, samples] : expected) {
    INFO(name);
    REQUIRE(by_name.count(name) == 1);
    const auto& st = x.streams[by_name[name]];
    REQUIRE(st.info.channel_count == 5);
    REQUIRE(st.time_stamps.size() == samples.size());
    for (std::size_t i = 0; i < samples.size(); ++i) {
      CHECK(st.time_stamps[i] == to_xdf_seconds(samples[i].receive_time));
      CHECK(st.time_series[0][i] == static_cast<float>(samples[i].timestamp_ms));
      for (std::size_t k = 0; k < 4; ++k)
        CHECK(same_float_bits(st.time_series[1 + k][i], samples[i].wxyz[k]));
    }
  }
  const auto& kinect = x.streams[by_name.at("kinect_v2 bodies")];
  REQUIRE(kinect.info.channel_count == 203);
  CHECK(kinect.info.channels.at(3).at("label") == "SpineBase_px");
  CHECK(kinect.info.channels.at(202).at("label") == "ThumbRight_state");
  REQUIRE(kinect.time_stamps.size() == s.bodies.size());
  for (std::size_t i = 0; i < s.bodies.size(); ++i) {
    const auto& b = s.bodies[i];
    CHECK(kinect.time_stamps[i] == to_xdf_seconds(b.receive_time));
    CHECK(kinect.time_series[0][i] == static_cast<float>(b.relative_time_ticks));
    CHECK(kinect.time_series[1][i] == static_cast<float>(b.tracking_id >> 32));
    CHECK(kinect.time_series[2][i] == static_cast<float>(b.tracking_id & 0xFFFFFFFFu));
    for (std::size_t j = 0; j < 25; ++j) {
      const std::size_t c = 3 + 8 * j;
      CHECK(kinect.time_series[c + 0][i] == static_cast<float>(b.joints[j].position_m[0]));
      CHECK(kinect.time_series[c + 2][i] == static_cast<float>(b.joints[j].position_m[2]));
      CHECK(kinect.time_series[c + 3][i] == static_cast<float>(b.joints[j].orientation_wxyz[0]));
      CHECK(kinect.time_series[c + 6][i] == static_cast<float>(b.joints[j].orientation_wxyz[3]));
      CHECK(kinect.time_series[c + 7][i] == static_cast<float>(b.joints[j].tracking_state));
    }
  }
  std::vector<std::pair<std::string, double>> events;
  for (const auto& ev : x.eventMap) events.emplace_back(ev.first.first, ev.first.second);
  REQUIRE(events.size() == s.events.size());
  for (std::size_t i = 0; i < events.size(); ++i) {
    CHECK(events[i].first == s.events[i].json);
    CHECK(events[i].second == to_xdf_seconds(s.events[i].time));
  }
  std::filesystem::remove(path);
}

namespace {

/// Starts `argv` (a recorder writing `path`) with stdout and stderr on a
/// pipe, finds the UDP port it bound in its output (a line that is just the
/// port, or "127.0.0.1:PORT"), sends watch packets at 1 kHz for
/// `kill_after_ms`, SIGKILLs it, and checks that every packet sent more than
/// 100 ms before the kill is in the file.
void kill_test(const std::vector<std::string>& argv, const std::string& path, int kill_after_ms) {
  int out[2];
  REQUIRE(::pipe(out) == 0);
  const pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::dup2(out[1], STDOUT_FILENO);
    ::dup2(out[1], STDERR_FILENO);
    ::close(out[0]);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execv(args[0], args.data());
    ::_exit(127);
  }
  ::close(out[1]);
  // The pipe stays open until the recorder is dead: it keeps writing reports.
  std::string line;
  int port = 0;
  char c = 0;
  while (port == 0 && ::read(out[0], &c, 1) == 1) {
    if (c != '\n') {
      line += c;
      continue;
    }
    const auto at = line.find("127.0.0.1:");
    if (at != std::string::npos)
      port = std::atoi(line.c_str() + at + 10);
    else if (!line.empty() && line.find_first_not_of("0123456789") == std::string::npos)
      port = std::stoi(line);
    line.clear();
  }
  REQUIRE(port > 0);

  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  to.sin_port = htons(static_cast<std::uint16_t>(port));
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  std::vector<Clock::time_point> sent;
  Clock::time_point killed;
  for (std::uint32_t i = 0;; ++i) {
    if (Clock::now() - start >= std::chrono::milliseconds(kill_after_ms)) {
      killed = Clock::now();
      ::kill(pid, SIGKILL);
      break;
    }
    unsigned char packet[24] = {};
    const std::uint32_t sensor = i % 3;
    const float w = 1.0f;
    std::uint32_t w_bits = 0;
    std::memcpy(&w_bits, &w, 4);
    for (int k = 0; k < 4; ++k) {
      packet[k] = static_cast<unsigned char>(sensor >> (8 * k));
      packet[4 + k] = static_cast<unsigned char>(i >> (8 * k));
      packet[8 + k] = static_cast<unsigned char>(w_bits >> (8 * k));
    }
    REQUIRE(::sendto(fd, packet, sizeof packet, 0, reinterpret_cast<const sockaddr*>(&to), sizeof to) == 24);
    sent.push_back(Clock::now());
    std::this_thread::sleep_until(start + std::chrono::microseconds(1000) * (i + 1));
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  ::close(out[0]);
  ::close(fd);
  REQUIRE(WIFSIGNALED(status));
  CHECK(WTERMSIG(status) == SIGKILL);

  std::ifstream in(path, std::ios::binary);
  SessionLogReader reader(in, path);
  std::set<std::uint32_t> present;
  while (auto record = reader.next())
    if (const auto* w = std::get_if<WatchSample>(&record->data)) present.insert(w->timestamp_ms);
  CHECK(reader.xdf().end() != XdfEnd::not_yet);
  std::size_t old_packets = 0, recent_present = 0, recent = 0;
  for (std::uint32_t i = 0; i < sent.size(); ++i) {
    if (killed - sent[i] > std::chrono::milliseconds(100)) {
      ++old_packets;
      const double age_ms = std::chrono::duration<double, std::milli>(killed - sent[i]).count();
      INFO("packet " << i << " sent " << age_ms << " ms before the kill");
      CHECK(present.count(i) == 1);
    } else {
      ++recent;
      recent_present += present.count(i);
    }
  }
  CHECK(old_packets > 200);
  WARN(argv[0] << ": kill after " << kill_after_ms << " ms: " << sent.size() << " packets sent, "
               << present.size() << " in the log; of the " << recent << " sent in the last 100 ms, "
               << recent_present << " were saved; file ends "
               << (reader.xdf().end() == XdfEnd::clean ? "clean" : "truncated") << " at byte "
               << reader.xdf().stopped_at());
  std::filesystem::remove(path);
}

}  // namespace

TEST_CASE("kill test: SIGKILL of a recorder loses nothing sent more than 100 ms before",
          "[session_log][kill]") {
  for (const int kill_after_ms : {350, 800}) {
    const std::string path = temp_path("kill_" + std::to_string(kill_after_ms) + ".xdf");
    kill_test({PRESENTPOSTURES_XDF_RECORD_HELPER, path}, path, kill_after_ms);
  }
}

#ifdef PRESENTPOSTURES_CLI_PROGRAM
TEST_CASE("kill test: SIGKILL of `presentpostures receive` loses nothing sent more than 100 ms before",
          "[session_log][kill][cli]") {
  for (const int kill_after_ms : {400, 900}) {
    const std::string path = temp_path("kill_cli_" + std::to_string(kill_after_ms) + ".xdf");
    kill_test({PRESENTPOSTURES_CLI_PROGRAM, "receive", "--bind", "127.0.0.1", "--port", "0", "-o", path},
              path, kill_after_ms);
  }
}
#endif
