// A consumer's program: calibrates one synthetic sensor and checks eq. (1).
#include <cstdio>
#include <presentpostures/presentpostures.hpp>
#include <vector>

int main() {
  using namespace presentpostures;
  const Quaterniond earth_q_sensor_aligned(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
  const Quaterniond world_q_earth = coordinate_offset(earth_q_sensor_aligned, paper_alignment_pose<double>());
  const Quaterniond world_q_bone_default = Quaterniond::Identity();
  const Quaterniond earth_q_sensor_default(Eigen::AngleAxisd(-1.1, Eigen::Vector3d::UnitY()));
  const Quaterniond sensor_q_bone = bone_offset(world_q_earth, earth_q_sensor_default, world_q_bone_default);
  const CalibratedSensord sensor(world_q_earth, sensor_q_bone);
  const double error = angular_distance(sensor.world_q_bone(earth_q_sensor_default), world_q_bone_default);
  std::printf("presentpostures %s consumer: default-pose error %.3g rad\n", version_string, error);
  return error < 1e-12 ? 0 : 1;
}
