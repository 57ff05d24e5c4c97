// KinectV2-OSC bodies: frame assembly from the real Labanotation recording
// sent message by message, several bodies, missing joints, every rejection
// reason, bundles, and the receiver over loopback.
#include <catch2/catch.hpp>

#include <arpa/inet.h>
#include <lo/lo_lowlevel.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <presentpostures/adapters/kinect_osc.hpp>
#include <presentpostures/io/kinect_files.hpp>
#include <random>
#include <string>
#include <vector>

using namespace presentpostures;
using namespace presentpostures::adapters;

namespace {

using Datagram = std::vector<std::uint8_t>;

std::vector<kinect_v2::BodyFrame> laban_frames() {
  return io::read_laban_csv_file(std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/laban_kinect_drawlines.csv")
      .frames;
}

Datagram serialise(lo_message m, const std::string& path) {
  std::size_t size = 0;
  void* bytes = lo_message_serialise(m, path.c_str(), nullptr, &size);
  Datagram out(static_cast<std::uint8_t*>(bytes), static_cast<std::uint8_t*>(bytes) + size);
  std::free(bytes);
  lo_message_free(m);
  return out;
}

Datagram joint_message(const std::string& path, float x, float y, float z, const char* state) {
  lo_message m = lo_message_new();
  lo_message_add_float(m, x);
  lo_message_add_float(m, y);
  lo_message_add_float(m, z);
  lo_message_add_string(m, state);
  return serialise(m, path);
}

/// An OSC bundle of `elements` (time tag immediate), framed by liblo.
Datagram bundle_of(const std::vector<std::pair<std::string, lo_message>>& messages) {
  lo_bundle bundle = lo_bundle_new(lo_timetag{0U, 1U});
  for (const auto& [path, m] : messages) lo_bundle_add_message(bundle, path.c_str(), m);
  std::size_t size = 0;
  void* bytes = lo_bundle_serialise(bundle, nullptr, &size);
  Datagram out(static_cast<std::uint8_t*>(bytes), static_cast<std::uint8_t*>(bytes) + size);
  std::free(bytes);
  lo_bundle_free_recursive(bundle);
  return out;
}

struct Collected {
  std::vector<OscBodyFrame> frames;
  void operator()(const OscBodyFrame& frame) { frames.push_back(frame); }
};

void feed(KinectOscAssembler& assembler, const Datagram& d, Nanoseconds t, Collected& out) {
  assembler.handle_datagram(d.data(), d.size(), t, out);
}

void check_accounting(const KinectOscAssembler& assembler) {
  const KinectOscCounters& c = assembler.counters();
  CHECK(c.messages == c.accepted + c.rejected_total());
}

}  // namespace

TEST_CASE("a real recording sent as KinectV2-OSC messages assembles to the same bodies", "[kinect_osc]") {
  const auto frames = laban_frames();
  REQUIRE(frames.size() == 213);
  KinectOscAssembler assembler;
  Collected out;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const Nanoseconds t0 = kinect_v2::frame_time(frames[k]);
    std::int64_t step = 0;
    for (const Datagram& d : kinect_osc_datagrams(frames[k].bodies[0]))
      feed(assembler, d, t0 + Nanoseconds(1000 * step++), out);
  }
  REQUIRE(out.frames.size() == frames.size());
  check_accounting(assembler);
  CHECK(assembler.counters().rejected_total() == 0);
  CHECK(assembler.counters().frames[static_cast<std::size_t>(FrameEnd::complete)] == frames.size());
  for (std::size_t k = 0; k < frames.size(); ++k) {
    const OscBodyFrame& got = out.frames[k];
    CHECK(got.end == FrameEnd::complete);
    CHECK(got.receive_time == kinect_v2::frame_time(frames[k]));  // the first message's time
    CHECK(got.last_receive_time == got.receive_time + Nanoseconds(26000));
    CHECK(got.joint_count_received() == kinect_v2::joint_count);
    CHECK(got.body.tracking_id == io::file_body_tracking_id);
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      const auto& want = frames[k].bodies[0].joints[j];
      const auto& have = got.body.joints[j];
      for (std::size_t c = 0; c < 3; ++c)  // float on the wire, as the SDK's CameraSpacePoint
        CHECK(have.camera_position_m[c] ==
              static_cast<double>(static_cast<float>(want.camera_position_m[c])));
      CHECK(have.tracking_state == want.tracking_state);
      CHECK(!have.orientation_xyzw);
    }
  }
}

TEST_CASE("two interleaved bodies, missing joints, repeats and quiet gaps", "[kinect_osc]") {
  const auto frames = laban_frames();
  kinect_v2::Body a = frames[0].bodies[0];
  kinect_v2::Body b = frames[1].bodies[0];
  a.tracking_id = 72057594037929136ull;  // SDK ids are large 64-bit numbers
  b.tracking_id = 72057594037929137ull;
  const auto da = kinect_osc_datagrams(a);
  const auto db = kinect_osc_datagrams(b, {HandData{true, HandState::Open, TrackingConfidence::High},
                                           HandData{true, HandState::Lasso, TrackingConfidence::Low}});
  KinectOscAssembler assembler;
  Collected out;
  for (std::size_t i = 0; i < da.size(); ++i) {
    feed(assembler, da[i], Nanoseconds(static_cast<std::int64_t>(i)), out);
    feed(assembler, db[i], Nanoseconds(static_cast<std::int64_t>(i)), out);
  }
  REQUIRE(out.frames.size() == 2);
  CHECK(out.frames[0].body.tracking_id == a.tracking_id);
  CHECK(out.frames[1].body.tracking_id == b.tracking_id);
  CHECK(out.frames[1].hands[0].state == HandState::Open);
  CHECK(out.frames[1].hands[0].confidence == TrackingConfidence::High);
  CHECK(out.frames[1].hands[1].state == HandState::Lasso);

  SECTION("a frame without some joints ends when a joint repeats") {
    out.frames.clear();
    for (std::size_t i = 0; i < da.size(); ++i)
      if (i != 3 && i != 24) feed(assembler, da[i], std::chrono::milliseconds(100), out);
    CHECK(out.frames.empty());
    CHECK(assembler.open_frames() == 1);
    feed(assembler, da[0], std::chrono::milliseconds(133), out);  // the next frame starts
    REQUIRE(out.frames.size() == 1);
    CHECK(out.frames[0].end == FrameEnd::repeated);
    CHECK(out.frames[0].joint_count_received() == 23);
    CHECK(!out.frames[0].has_joint(kinect_v2::JointType::Head));
    CHECK(!out.frames[0].has_joint(kinect_v2::JointType::ThumbRight));
    CHECK(out.frames[0].has_joint(kinect_v2::JointType::SpineBase));
    CHECK(out.frames[0].body.joints[3].tracking_state == kinect_v2::TrackingState::NotTracked);
    CHECK(assembler.counters().missing_joints == 2);
    SECTION("and a lone joint is emitted after the quiet gap, not before") {
      const Nanoseconds last = std::chrono::milliseconds(133);
      assembler.flush(last + assembler.options().frame_gap - Nanoseconds(1), out);
      CHECK(out.frames.size() == 1);
      REQUIRE(assembler.next_deadline() == last + assembler.options().frame_gap);
      assembler.flush(last + assembler.options().frame_gap, out);
      REQUIRE(out.frames.size() == 2);
      CHECK(out.frames[1].end == FrameEnd::quiet_gap);
      CHECK(out.frames[1].joint_count_received() == 1);
      CHECK(assembler.open_frames() == 0);
      CHECK(!assembler.next_deadline());
    }
  }
  check_accounting(assembler);
}

TEST_CASE("malformed messages are counted by reason and rejected", "[kinect_osc]") {
  KinectOscAssembler assembler;
  Collected out;
  const auto expect = [&](const Datagram& d, OscRejection reason) {
    const std::uint64_t before = assembler.counters().rejected_count(reason);
    feed(assembler, d, Nanoseconds(0), out);
    CHECK(assembler.counters().rejected_count(reason) == before + 1);
  };
  const std::string joint = "/bodies/7/joints/WristRight";
  expect(joint_message("/bodies/7/joints/Wrist", 0, 0, 1, "Tracked"), OscRejection::unknown_joint);
  expect(joint_message("/bodies/7/joints/", 0, 0, 1, "Tracked"), OscRejection::unknown_joint);
  expect(joint_message("/bodies/7/feet/Left", 0, 0, 1, "Tracked"), OscRejection::unknown_address);
  expect(joint_message("/bodies/7", 0, 0, 1, "Tracked"), OscRejection::unknown_address);
  expect(joint_message("/body/7/joints/WristRight", 0, 0, 1, "Tracked"), OscRejection::unknown_address);
  expect(joint_message("/bodies/7x/joints/WristRight", 0, 0, 1, "Tracked"), OscRejection::bad_tracking_id);
  expect(joint_message("/bodies//joints/WristRight", 0, 0, 1, "Tracked"), OscRejection::bad_tracking_id);
  expect(joint_message("/bodies/18446744073709551616/joints/WristRight", 0, 0, 1, "Tracked"),
         OscRejection::bad_tracking_id);
  expect(joint_message(joint, std::numeric_limits<float>::quiet_NaN(), 0, 1, "Tracked"),
         OscRejection::not_finite);
  expect(joint_message(joint, 0, std::numeric_limits<float>::infinity(), 1, "Tracked"),
         OscRejection::not_finite);
  expect(joint_message(joint, 0, 0, 1e6f, "Tracked"), OscRejection::out_of_range);
  expect(joint_message(joint, 0, 0, 1, "tracked"), OscRejection::unknown_tracking_state);
  {
    lo_message m = lo_message_new();  // ,fffi
    for (int i = 0; i < 3; ++i) lo_message_add_float(m, 0.5f);
    lo_message_add_int32(m, 2);
    expect(serialise(m, joint), OscRejection::wrong_types);
  }
  {
    lo_message m = lo_message_new();  // ,ddds: doubles are not what the sender sends
    for (int i = 0; i < 3; ++i) lo_message_add_double(m, 0.5);
    lo_message_add_string(m, "Tracked");
    expect(serialise(m, joint), OscRejection::wrong_types);
  }
  {
    lo_message m = lo_message_new();
    lo_message_add_string(m, "Open");
    expect(serialise(m, "/bodies/7/hands/Left"), OscRejection::wrong_types);
  }
  {
    lo_message m = lo_message_new();
    lo_message_add_string(m, "Fist");
    lo_message_add_string(m, "High");
    expect(serialise(m, "/bodies/7/hands/Left"), OscRejection::unknown_hand_state);
  }
  {
    lo_message m = lo_message_new();
    lo_message_add_string(m, "Open");
    lo_message_add_string(m, "Medium");
    expect(serialise(m, "/bodies/7/hands/Right"), OscRejection::unknown_hand_state);
  }
  {
    lo_message m = lo_message_new();
    lo_message_add_string(m, "Open");
    lo_message_add_string(m, "High");
    expect(serialise(m, "/bodies/7/hands/Middle"), OscRejection::unknown_address);
  }
  // Not OSC: empty, text, a message cut short, a type tag string without its comma.
  expect(Datagram{}, OscRejection::not_osc);
  expect(Datagram{'h', 'e', 'l', 'l', 'o', 0, 0, 0}, OscRejection::not_osc);
  Datagram good = joint_message(joint, 0, 0, 1, "Tracked");
  expect(Datagram(good.begin(), good.end() - 4), OscRejection::not_osc);
  expect(Datagram(good.begin(), good.begin() + 5), OscRejection::not_osc);
  Datagram no_comma = good;
  no_comma[28] = 'x';  // the ',' of ",fffs" after the 28-byte padded address
  expect(no_comma, OscRejection::not_osc);
  expect(Datagram(assembler.options().max_datagram_bytes + 1, 0), OscRejection::oversized);
  CHECK(assembler.counters().accepted == 0);
  CHECK(out.frames.empty());
  check_accounting(assembler);

  // Random bytes never crash and always end in one outcome.
  std::mt19937 random(17);
  for (int n = 0; n < 2000; ++n) {
    Datagram noise(random() % 200);
    for (auto& byte : noise) byte = static_cast<std::uint8_t>(random());
    if (!noise.empty() && n % 2 == 0) noise[0] = '/';
    feed(assembler, noise, Nanoseconds(0), out);
  }
  check_accounting(assembler);
}

TEST_CASE("bundles: taken element by element; oversized or deep ones rejected whole", "[kinect_osc]") {
  const auto frames = laban_frames();
  const kinect_v2::Body& body = frames[5].bodies[0];
  KinectOscAssembler assembler;
  Collected out;
  {
    std::vector<std::pair<std::string, lo_message>> messages;
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      lo_message m = lo_message_new();
      for (const double v : body.joints[j].camera_position_m) lo_message_add_float(m, static_cast<float>(v));
      lo_message_add_string(m, "Tracked");
      messages.emplace_back("/bodies/1/joints/" + std::string(kinect_v2::joint_names[j]), m);
    }
    for (const char* hand : {"Left", "Right"}) {
      lo_message m = lo_message_new();
      lo_message_add_string(m, "Closed");
      lo_message_add_string(m, "High");
      messages.emplace_back(std::string("/bodies/1/hands/") + hand, m);
    }
    feed(assembler, bundle_of(messages), Nanoseconds(5), out);
  }
  REQUIRE(out.frames.size() == 1);
  CHECK(out.frames[0].end == FrameEnd::complete);
  CHECK(out.frames[0].hands[1].state == HandState::Closed);
  CHECK(out.frames[0].body.joints[4].camera_position_m[0] ==
        static_cast<double>(static_cast<float>(body.joints[4].camera_position_m[0])));
  CHECK(assembler.counters().datagrams == 1);
  CHECK(assembler.counters().messages == 27);

  std::vector<std::pair<std::string, lo_message>> many;
  for (std::size_t i = 0; i <= assembler.options().max_bundle_elements; ++i) {
    lo_message m = lo_message_new();
    lo_message_add_string(m, "Open");
    lo_message_add_string(m, "High");
    many.emplace_back("/bodies/2/hands/Left", m);
  }
  const Datagram big = bundle_of(many);
  REQUIRE(big.size() <= assembler.options().max_datagram_bytes);
  feed(assembler, big, Nanoseconds(6), out);
  CHECK(assembler.counters().rejected_count(OscRejection::oversized) == 1);
  CHECK(assembler.open_frames() == 0);  // nothing of it was taken

  // Nesting: a bundle inside a bundle inside ... deeper than allowed.
  lo_bundle inner = lo_bundle_new(lo_timetag{0U, 1U});
  {
    lo_message m = lo_message_new();
    lo_message_add_string(m, "Open");
    lo_message_add_string(m, "High");
    lo_bundle_add_message(inner, "/bodies/3/hands/Left", m);
  }
  for (std::size_t depth = 1; depth <= assembler.options().max_bundle_depth; ++depth) {
    lo_bundle outer = lo_bundle_new(lo_timetag{0U, 1U});
    lo_bundle_add_bundle(outer, inner);
    inner = outer;
  }
  std::size_t size = 0;
  void* bytes = lo_bundle_serialise(inner, nullptr, &size);
  const Datagram deep(static_cast<std::uint8_t*>(bytes), static_cast<std::uint8_t*>(bytes) + size);
  std::free(bytes);
  lo_bundle_free_recursive(inner);
  feed(assembler, deep, Nanoseconds(7), out);
  CHECK(assembler.counters().rejected_count(OscRejection::oversized) == 2);
  CHECK(assembler.open_frames() == 0);

  // A bundle whose element length runs past its end.
  Datagram cut = bundle_of({{"/bodies/4/hands/Left", [] {
                               lo_message m = lo_message_new();
                               lo_message_add_string(m, "Open");
                               lo_message_add_string(m, "High");
                               return m;
                             }()}});
  cut[19] = static_cast<std::uint8_t>(cut[19] + 8);
  feed(assembler, cut, Nanoseconds(8), out);
  CHECK(assembler.counters().rejected_count(OscRejection::not_osc) == 1);
  check_accounting(assembler);
}

TEST_CASE("more bodies than max_bodies: the extra body is rejected until a slot frees", "[kinect_osc]") {
  KinectOscOptions options;
  options.max_bodies = 2;
  KinectOscAssembler assembler(options);
  Collected out;
  for (int id = 1; id <= 3; ++id)
    feed(assembler, joint_message("/bodies/" + std::to_string(id) + "/joints/Head", 0, 0, 2, "Tracked"),
         Nanoseconds(0), out);
  CHECK(assembler.counters().rejected_count(OscRejection::body_cap_reached) == 1);
  CHECK(assembler.open_frames() == 2);
  assembler.flush(options.frame_gap, out);
  CHECK(out.frames.size() == 2);
  feed(assembler, joint_message("/bodies/3/joints/Head", 0, 0, 2, "Tracked"), options.frame_gap, out);
  CHECK(assembler.open_frames() == 1);
  check_accounting(assembler);
}

TEST_CASE("the receiver over loopback: frames from datagrams, oversized datagrams seen as such",
          "[kinect_osc]") {
  KinectOscReceiverOptions options;
  options.bind_address = "127.0.0.1";
  options.port = 0;
  KinectOscReceiver receiver(options);
  REQUIRE(receiver.port() != 0);
  const auto frames = laban_frames();
  presentpostures::detail::FileDescriptor sender = presentpostures::detail::open_udp_socket();
  const sockaddr_in to = presentpostures::detail::ipv4_socket_address(0x7F000001u, receiver.port());
  const auto send = [&](const Datagram& d) {
    REQUIRE(::sendto(sender.get(), d.data(), d.size(), 0, reinterpret_cast<const sockaddr*>(&to),
                     sizeof to) == static_cast<ssize_t>(d.size()));
  };
  for (std::size_t k = 0; k < 3; ++k)
    for (const Datagram& d : kinect_osc_datagrams(frames[k].bodies[0])) send(d);
  send(Datagram(options.assembly.max_datagram_bytes + 100, '/'));
  Collected out;
  const Nanoseconds deadline = presentpostures::detail::steady_now() + std::chrono::seconds(20);
  while (receiver.counters().datagrams < 3 * 27 + 1 && presentpostures::detail::steady_now() < deadline)
    receiver.poll_once(std::chrono::milliseconds(50), out);
  REQUIRE(out.frames.size() == 3);
  CHECK(receiver.counters().rejected_count(OscRejection::oversized) == 1);
  for (std::size_t k = 0; k < 3; ++k) {
    CHECK(out.frames[k].end == FrameEnd::complete);
    CHECK(out.frames[k].body.joints[10].camera_position_m[1] ==
          static_cast<double>(static_cast<float>(frames[k].bodies[0].joints[10].camera_position_m[1])));
  }
  INFO(receiver.describe());
}

TEST_CASE("orientations from positions: the rest pose, any rigid turn of it, and the SDK's bone axes",
          "[kinect_osc]") {
  const auto skeleton = kinect_v2::skeleton<double>();
  const auto rest = skeleton.rest_pose();
  std::mt19937 random(11);
  std::normal_distribution<double> normal;
  for (int n = 0; n < 200; ++n) {
    // n == 0: the rest pose itself; then random rigid turns of it.
    const Quaterniond turn =
        n == 0 ? Quaterniond::Identity()
               : Quaterniond(normal(random), normal(random), normal(random), normal(random)).normalized();
    std::vector<Quaterniond> turned;
    for (const auto& q : rest) turned.push_back(turn * q);
    const auto positions = skeleton.joint_positions(Eigen::Vector3d(0.2, -0.3, 2.4), turned);
    kinect_v2::Body body;
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j)
      for (int c = 0; c < 3; ++c)
        body.joints[j].camera_position_m[static_cast<std::size_t>(c)] = positions[j][c];
    derive_orientations(body);
    for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
      INFO(kinect_v2::joint_names[j] << " turn " << n);
      const auto& q = body.joints[j].orientation_xyzw;
      if (kinect_v2::is_leaf(static_cast<kinect_v2::JointType>(j))) {
        CHECK(!q);
        continue;
      }
      REQUIRE(q);
      const Quaterniond derived((*q)[3], (*q)[0], (*q)[1], (*q)[2]);
      CHECK(derived.angularDistance(turned[j]) < 1e-6);
    }
  }
  // The real KERAAL recording has the SDK's orientations: the derived bones point the same way.
  const auto recording = io::read_keraal_file(
      std::string(PRESENTPOSTURES_TEST_DATA_DIR) + "/keraal_G3_kinect_ELK_P1T1.txt", 30.0);
  double worst_axis = 0;
  for (const auto& frame : recording.frames) {
    kinect_v2::Body body = frame.bodies[0];
    derive_orientations(body);
    for (std::size_t j = 1; j < kinect_v2::joint_count; ++j) {
      if (kinect_v2::is_leaf(static_cast<kinect_v2::JointType>(j))) continue;
      const auto& sdk = *frame.bodies[0].joints[j].orientation_xyzw;
      const auto& ours = *body.joints[j].orientation_xyzw;
      const Eigen::Vector3d sdk_axis = Quaterniond(sdk[3], sdk[0], sdk[1], sdk[2]) * Eigen::Vector3d::UnitY();
      const Eigen::Vector3d our_axis =
          Quaterniond(ours[3], ours[0], ours[1], ours[2]) * Eigen::Vector3d::UnitY();
      worst_axis = std::max(worst_axis, std::acos(std::min(1.0, sdk_axis.dot(our_axis))));
    }
  }
  INFO("worst bone axis difference to the SDK " << worst_axis * 180 / 3.14159265358979 << " deg");
  // The SDK's axis runs parent -> joint (tests/data/README.md); the file's rounded positions
  // move short bones' directions by up to 0.14 deg.
  CHECK(worst_axis < 0.5 * 3.14159265358979 / 180);
  // A missing end leaves that bone and every bone below it without orientation.
  kinect_v2::Body body = recording.frames[0].bodies[0];
  body.joints[kinect_v2::index(kinect_v2::JointType::ElbowLeft)].camera_position_m[0] =
      std::numeric_limits<double>::quiet_NaN();
  derive_orientations(body);
  CHECK(!body.joints[kinect_v2::index(kinect_v2::JointType::ElbowLeft)].orientation_xyzw);
  CHECK(!body.joints[kinect_v2::index(kinect_v2::JointType::WristLeft)].orientation_xyzw);
  CHECK(!body.joints[kinect_v2::index(kinect_v2::JointType::HandLeft)].orientation_xyzw);
  CHECK(body.joints[kinect_v2::index(kinect_v2::JointType::ElbowRight)].orientation_xyzw);
}
