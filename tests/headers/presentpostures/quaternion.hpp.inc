// Instantiates the header's main templates (scripts/header_tu.sh): both Scalars.
template <class Scalar>
Scalar presentpostures_check_quaternion(const std::vector<presentpostures::Quaternion<Scalar>>& samples) {
  using namespace presentpostures;
  const auto mean = average_orientations(samples);
  const Quaternion<Scalar> q = from_wxyz<Scalar>(1, 0, 0, 0);
  return mean ? angular_distance(mean->mean, q) + rotation_angle(q) : Scalar(0);
}
template double presentpostures_check_quaternion(const std::vector<presentpostures::Quaterniond>&);
template float presentpostures_check_quaternion(const std::vector<presentpostures::Quaternionf>&);
