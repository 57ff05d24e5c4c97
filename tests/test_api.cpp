// The public API's boundaries and conveniences (issue 18): unit-norm
// tolerance for float data, refusals with an enum reason, options from `{}`,
// mixed literal types, the single-channel resample, frame times without the
// grid, Eigen positions, one adapters namespace, d/f aliases, the version rule.

// Preconditions throw here instead of aborting, so a test can see that one fires.
#include <stdexcept>
#define PRESENTPOSTURES_ASSERT(cond, msg)     \
  do {                                        \
    if (!(cond)) throw std::logic_error(msg); \
  } while (false)

#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <limits>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/adapters/smartwatch_udp.hpp>
#include <presentpostures/auto_calibration.hpp>
#include <presentpostures/calibration.hpp>
#include <presentpostures/clock.hpp>
#include <presentpostures/fusion.hpp>
#include <presentpostures/ink.hpp>
#include <presentpostures/io/svg.hpp>
#include <presentpostures/latency.hpp>
#include <presentpostures/quaternion.hpp>
#include <presentpostures/resample.hpp>
#include <presentpostures/setups.hpp>
#include <presentpostures/skeleton.hpp>
#include <presentpostures/version.hpp>
#include <random>
#include <type_traits>
#include <vector>

using namespace presentpostures;
using namespace std::chrono_literals;

namespace {

// A two-bone chain: root of length 0 at the origin, then a 0.3 m bone.
Skeletond two_bones() {
  Skeletond skeleton;
  const std::size_t root = skeleton.add_bone("root", no_parent, 0.0, Quaterniond::Identity());
  skeleton.add_bone("arm", root, 0.3, Quaterniond::Identity());
  return skeleton;
}

}  // namespace

TEST_CASE("from_wxyz / from_xyzw take mixed literal types", "[api]") {
  const auto q = from_wxyz(1, 0, 0.0, 0);
  static_assert(std::is_same_v<decltype(q), const Quaterniond>);
  CHECK(q.w() == 1.0);
  const auto f = from_wxyz(1.0f, 0, 0, 0);
  static_assert(std::is_same_v<decltype(f), const Quaternionf>);
  const auto forced = from_wxyz<float>(0.5, 0.5, 0.5, 0.5);
  static_assert(std::is_same_v<decltype(forced), const Quaternionf>);
  const auto ints = from_xyzw(0, 0, 1, 0);  // all integers: double
  static_assert(std::is_same_v<decltype(ints), const Quaterniond>);
  CHECK(ints.z() == 1.0);
  CHECK(ints.w() == 0.0);
  const auto last = from_xyzw(1, 2.0f, 3, 4);
  CHECK(to_wxyz(last) == Eigen::Vector4f(4, 1, 2, 3));
}

TEST_CASE("joint_positions accepts float-rounded quaternions and normalises them", "[api][robust]") {
  const Skeletond skeleton = two_bones();
  // The case: 5-digit components, |q| - 1 = 4.5e-6, which aborted before.
  const Quaternionf rounded(0.70711f, 0, 0, 0.70711f);
  const Quaterniond as_double = rounded.cast<double>();
  REQUIRE(is_off_unit(as_double));  // beyond the old 1e-6
  REQUIRE(is_near_unit(as_double));
  const auto positions =
      skeleton.joint_positions(Eigen::Vector3d::Zero(), {Quaterniond::Identity(), as_double});
  // 90 degrees about z takes +y to -x; normalised, so the bone keeps its length.
  CHECK((positions[1] - Eigen::Vector3d(-0.3, 0, 0)).norm() < 1e-9);
  CHECK(std::abs(positions[1].norm() - 0.3) < 1e-15);

  // Unit quaternions are used as they are: bit for bit the plain rotation.
  std::mt19937_64 rng(18);
  std::normal_distribution<double> normal;
  for (int i = 0; i < 1000; ++i) {
    const Quaterniond q = Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
    const auto p = skeleton.joint_positions(Eigen::Vector3d::Zero(), {Quaterniond::Identity(), q});
    REQUIRE(p[1] == Eigen::Vector3d(q * Eigen::Vector3d(0, 0.3, 0)));
  }

  // float skeletons with float data, every rounding of random unit quaternions.
  Skeletonf skeleton_f;
  skeleton_f.add_bone("root", no_parent, 0.0f, Quaternionf::Identity());
  skeleton_f.add_bone("arm", 0, 0.3f, Quaternionf::Identity());
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector4d c(normal(rng), normal(rng), normal(rng), normal(rng));
    const Eigen::Vector4d u = c.normalized();
    // Printed with 5 decimals (as "0.70711"), read back as float.
    Eigen::Vector4f printed;
    for (int k = 0; k < 4; ++k) {
      char text[32];
      std::snprintf(text, sizeof text, "%.5f", u(k));
      printed(k) = std::stof(text);
    }
    REQUIRE(is_near_unit(Quaternionf(printed(0), printed(1), printed(2), printed(3))));
    const Quaternionf q = from_wxyz(printed);
    const auto p = skeleton_f.joint_positions(Eigen::Vector3f::Zero(), {Quaternionf::Identity(), q});
    // Used as it is within 1e-6 of unit (rotating by s q scales by up to 1 +- 2 (s^2 - 1)), else normalised.
    REQUIRE(std::abs(p[1].norm() - 0.3f) < 0.3f * 5e-6f);
  }
}

TEST_CASE("zero, NaN and far-from-unit quaternions are refused with a reason", "[api][robust]") {
  const Skeletond skeleton = two_bones();
  const Eigen::Vector3d root = Eigen::Vector3d::Zero();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto zero =
      skeleton.checked_joint_positions(root, {Quaterniond::Identity(), Quaterniond(0, 0, 0, 0)});
  CHECK_FALSE(zero);
  CHECK(zero.problem == PoseProblem::zero);
  CHECK(zero.bone == 1);
  CHECK(zero.message() == "bone 1: zero quaternion");
  const auto not_finite =
      skeleton.checked_joint_positions(root, {Quaterniond(nan, 0, 0, 1), Quaterniond::Identity()});
  CHECK(not_finite.problem == PoseProblem::not_finite);
  CHECK(not_finite.bone == 0);
  const auto scaled =
      skeleton.checked_joint_positions(root, {Quaterniond::Identity(), Quaterniond(1.001, 0, 0, 0)});
  CHECK(scaled.problem == PoseProblem::not_unit);
  const auto count = skeleton.checked_joint_positions(root, {Quaterniond::Identity()});
  CHECK(count.problem == PoseProblem::wrong_count);
  const auto fine =
      skeleton.checked_joint_positions(root, {Quaterniond::Identity(), Quaterniond(1.00005, 0, 0, 0)});
  REQUIRE(fine);
  CHECK(fine.problem == PoseProblem::none);
  CHECK(((*fine.positions)[1] - Eigen::Vector3d(0, 0.3, 0)).norm() < 1e-15);
  // The unchecked call keeps its precondition: a zero quaternion is a caller's bug.
  CHECK_THROWS_AS(skeleton.joint_positions(root, {Quaterniond::Identity(), Quaterniond(0, 0, 0, 0)}),
                  std::logic_error);
  CHECK_THROWS_AS(skeleton.chain_position(0, root, 1, {Quaterniond::Identity(), Quaterniond(nan, 0, 0, 0)}),
                  std::logic_error);
}

TEST_CASE("adapters normalise sensor quaternions", "[api][robust]") {
  // Smartwatch: float components as an Android phone sends them.
  adapters::SmartwatchPacket packet;
  packet.w = 0.70711f;
  packet.z = 0.70711f;
  const auto wire = adapters::encode_smartwatch_packet(packet);
  const auto parsed = adapters::parse_smartwatch_packet(wire.data(), wire.size());
  REQUIRE(parsed);
  CHECK(std::abs(parsed.sample->earth_q_sensor.norm() - 1.0f) < 2e-7f);
  CHECK_FALSE(parsed.sample->off_unit);
  packet.w = 2.0f;
  packet.z = 0.0f;
  const auto scaled_wire = adapters::encode_smartwatch_packet(packet);
  const auto scaled = adapters::parse_smartwatch_packet(scaled_wire.data(), scaled_wire.size());
  REQUIRE(scaled);
  CHECK(scaled.sample->off_unit);
  CHECK(scaled.sample->earth_q_sensor.isApprox(Quaternionf::Identity()));
  packet.w = 0.0f;
  const auto zero_wire = adapters::encode_smartwatch_packet(packet);
  const auto zero = adapters::parse_smartwatch_packet(zero_wire.data(), zero_wire.size());
  CHECK_FALSE(zero);
  CHECK(zero.rejection == adapters::PacketRejection::zero_quaternion);

  // Kinect: a 5-digit orientation is normalised; reached through adapters:: too.
  adapters::kinect_v2::Body body;
  body.joints[1].orientation_xyzw = std::array<double, 4>{0, 0, 0.70711, 0.70711};
  body.joints[1].camera_position_m = {0.1, 0.2, 2.5};
  body.joints[1].tracking_state = kinect_v2::TrackingState::Tracked;
  body.joints[0].orientation_xyzw = std::array<double, 4>{0, 0, 0, 0};
  const auto samples = adapters::kinect_v2::to_virtual_imu<double>(body, 0ns);
  REQUIRE(samples[1].world_q_bone);
  CHECK(std::abs(samples[1].world_q_bone->norm() - 1.0) < 1e-15);
  CHECK(body.joints[1].camera_position() == Eigen::Vector3d(0.1, 0.2, 2.5));
  CHECK(samples[1].world_position == body.joints[1].camera_position());
  CHECK(samples[0].orientation_status == kinect_v2::OrientationStatus::invalid);  // zero, not a leaf
}

namespace {
// An options struct can be passed as `{}` when a `const T&` parameter is copy-list-initialised
// from {}: an aggregate or a non-explicit default constructor, and no constructor that makes {}
// ambiguous. accepts_braces<T> is false otherwise (SFINAE), so the static_asserts below fail.
template <class T>
int take_options(const T&);
template <class T, class = void>
struct accepts_braces : std::false_type {};
template <class T>
struct accepts_braces<T, std::void_t<decltype(take_options<T>({}))>> : std::true_type {};

struct ExplicitDefault {  // the negative case: the trait can be false
  explicit ExplicitDefault() = default;
};
static_assert(!accepts_braces<ExplicitDefault>::value);

template <class... T>
constexpr bool all_accept_braces() {
  return (accepts_braces<T>::value && ...);
}
// Every public options struct of the core headers (metrics.hpp's: test_metrics; pipeline/, sim/ and
// the socket adapters' are not checked yet).
static_assert(
    all_accept_braces<AutoCalibrationOptionsd, AutoCalibrationOptionsf, CalibrationOptions<double>,
                      CalibrationOptions<float>, ClockOptions, FusionOptions, InkOptions<double>,
                      InkOptions<float>, LatencyOptions<double>, LatencyOptions<float>, TraceOptions,
                      io::SvgFigureOptions, StreamingResamplerd::Options, StreamingResamplerf::Options>());
}  // namespace

TEST_CASE("options from {} and refusal reasons as an enum plus a message", "[api]") {
  const std::vector<Quaterniond> still(5, from_wxyz(1, 0, 0, 0));
  const auto coordinate = estimate_coordinate_offset(still, {});
  REQUIRE(coordinate);
  CHECK(coordinate.reason == CalibrationRefusal::none);
  const auto defaults = estimate_coordinate_offset(still);
  CHECK(defaults.offset->isApprox(*coordinate.offset));
  const auto bone = estimate_bone_offset(*coordinate.offset, still, Quaterniond::Identity(), {});
  REQUIRE(bone);

  std::vector<Quaterniond> moving = still;
  moving.push_back(Quaterniond(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX())));
  const auto moved = estimate_coordinate_offset(moving, {});
  CHECK_FALSE(moved);
  CHECK(moved.reason == CalibrationRefusal::moved);
  CHECK(moved.refusal.find("moved") != std::string::npos);
  const auto empty = estimate_coordinate_offset(std::vector<Quaternionf>{}, {});
  static_assert(std::is_same_v<decltype(empty), const OffsetEstimatef>);
  CHECK(empty.reason == CalibrationRefusal::no_usable_samples);
  CHECK(std::string(to_string(empty.reason)) == "no usable samples");

  // Automatic calibration: {} for the options, each refusal with its enum.
  std::vector<Quaterniond> reference, sensor;
  for (int i = 0; i < 12; ++i) {
    reference.push_back(
        Quaterniond(Eigen::AngleAxisd(0.1 * i, Eigen::Vector3d(1, 0.5 * (i % 3), 0).normalized())));
    sensor.push_back(reference.back());
  }
  const auto solved = auto_calibrate(reference, sensor, {});
  REQUIRE(solved);
  CHECK(solved.reason == AutoCalibrationRefusal::none);
  CHECK(angular_distance(solved.sensor->sensor_q_bone(), Quaterniond::Identity()) < 1e-6);
  const auto few = auto_calibrate(std::vector<Quaterniond>(reference.begin(), reference.begin() + 5),
                                  std::vector<Quaterniond>(sensor.begin(), sensor.begin() + 5), {});
  CHECK(few.reason == AutoCalibrationRefusal::too_few_samples);
  CHECK(few.refusal.find("too few samples") != std::string::npos);
  sensor[3] = Quaterniond(0, 0, 0, 0);
  const auto zero = auto_calibrate(reference, sensor, {});
  CHECK(zero.reason == AutoCalibrationRefusal::bad_sensor);
  CHECK(zero.refusal == "sample 3: sensor orientation is a zero quaternion");
  std::vector<double> weights(reference.size(), 1.0);
  weights[3] = 0;  // the zero sample is left out, so the window is usable again
  CHECK(auto_calibrate(reference, sensor, weights, {}).reason == AutoCalibrationRefusal::none);
  weights[5] = -1;
  CHECK(auto_calibrate(reference, sensor, weights, {}).reason == AutoCalibrationRefusal::bad_weight);
  const std::vector<Quaterniond> resting(12, Quaterniond::Identity());
  CHECK(auto_calibrate(resting, resting, {}).reason == AutoCalibrationRefusal::too_little_motion);
  std::vector<Quaterniond> hinge;
  for (int i = 0; i < 12; ++i)
    hinge.push_back(Quaterniond(Eigen::AngleAxisd(0.1 * i, Eigen::Vector3d::UnitX())));
  CHECK(auto_calibrate(hinge, hinge, {}).reason == AutoCalibrationRefusal::single_axis_motion);

  // Other options structs and constructors take {} too.
  StreamingResamplerd resampler(FrameGrid(0ns, 10ms), 1, {});
  CHECK(resampler.channel_count() == 1);
  const ClockEstimator clock = estimate_clock(std::vector<ClockPacket>{{1ms, 0ms}, {12ms, 10ms}}, {});
  CHECK(clock.options().min_skew_span == ClockOptions{}.min_skew_span);
  CHECK(clock.segment_count() == 1);
}

TEST_CASE("single-channel resample: the multi-channel result, with frame times", "[api]") {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> normal;
  std::uniform_int_distribution<std::int64_t> step(5'000'000, 25'000'000);
  OrientationSeriesd series;
  Nanoseconds t(3'000'000);
  for (int i = 0; i < 500; ++i, t += Nanoseconds(step(rng)))
    series.push(t, Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized());
  const FrameGrid grid = FrameGrid::from_rate(0ns, 60);
  const ResampledFramesd one = resample(grid, series);
  const ResampledFramesd many = resample(grid, std::vector<OrientationSeriesd>{series});
  REQUIRE(one.frame_count == many.frame_count);
  REQUIRE(one.frame_count > 100);
  CHECK(one.channel_count == 1);
  for (std::size_t k = 0; k < one.frame_count; ++k) {
    REQUIRE(one.status_at(k, 0) == many.status_at(k, 0));
    if (one.status_at(k, 0) == FrameStatus::valid) REQUIRE(one.at(k, 0).coeffs() == many.at(k, 0).coeffs());
    REQUIRE(one.time(k) == grid.time(static_cast<std::int64_t>(k)));
    REQUIRE(one.time(k) == many.time(k));
  }
  CHECK(one.time(one.frame_count - 1) <= series.times().back());
  CHECK(grid.time(static_cast<std::int64_t>(one.frame_count)) > series.times().back());
  const auto none = resample(grid, OrientationSeriesd{});
  CHECK(none.frame_count == 0);
}

TEST_CASE("d/f aliases and the 0.x version rule", "[api]") {
  static_assert(std::is_same_v<PoseResultd, PoseResult<double>>);
  static_assert(std::is_same_v<OffsetEstimatef, OffsetEstimate<float>>);
  static_assert(std::is_same_v<ResampledFramesf, ResampledFrames<float>>);
  static_assert(std::is_same_v<kinect_v2::BodyPosed, kinect_v2::BodyPose<double>>);
  CHECK(std::abs(to_degrees(3.141592653589793) - 180.0) < 1e-12);
  CHECK(std::abs(to_radians(90.0f) - 1.5707964f) < 1e-7f);
  CHECK(compatible_with(version));
  CHECK(compatible_with({version.major, version.minor, 0}));
  CHECK_FALSE(compatible_with({version.major, version.minor, version.patch + 1}));
  CHECK_FALSE(compatible_with({version.major, version.minor + 1, 0}));
  CHECK_FALSE(compatible_with({version.major + 1, 0, 0}));
  if (version.major == 0) CHECK_FALSE(compatible_with({0, version.minor - 1, 0}));
}
