// A synthetic Kinect body for the tests and benchmarks of the online
// pipeline (tests/test_live.cpp, benchmarks/bench_live.cpp).

#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <presentpostures/adapters/kinect_v2.hpp>
#include <presentpostures/quaternion.hpp>
#include <vector>

namespace presentpostures::test {

/// The body `id` in the pose world_q_bone (one orientation per bone) with its
/// root at root_m (camera space), every joint Tracked; leaf joints carry no
/// orientation, as from the sensor.
inline kinect_v2::Body tracked_body(std::uint64_t id, const Eigen::Vector3d& root_m,
                                    const std::vector<Quaterniond>& world_q_bone) {
  const auto positions = kinect_v2::skeleton<double>().joint_positions(root_m, world_q_bone);
  kinect_v2::Body body;
  body.tracking_id = id;
  for (std::size_t j = 0; j < kinect_v2::joint_count; ++j) {
    auto& joint = body.joints[j];
    joint.camera_position_m = {positions[j].x(), positions[j].y(), positions[j].z()};
    joint.tracking_state = kinect_v2::TrackingState::Tracked;
    joint.orientation_xyzw = kinect_v2::is_leaf(static_cast<kinect_v2::JointType>(j))
                                 ? std::array<double, 4>{0, 0, 0, 0}
                                 : std::array<double, 4>{world_q_bone[j].x(), world_q_bone[j].y(),
                                                         world_q_bone[j].z(), world_q_bone[j].w()};
  }
  return body;
}

}  // namespace presentpostures::test
