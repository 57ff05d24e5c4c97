// Instantiates the header's main templates (scripts/header_tu.sh): one auto_calibrate per Scalar.
template <class Scalar>
presentpostures::AutoCalibrationEstimate<Scalar> presentpostures_check_auto_calibration(
    const std::vector<presentpostures::Quaternion<Scalar>>& world_q_bone,
    const std::vector<presentpostures::Quaternion<Scalar>>& earth_q_sensor) {
  return presentpostures::auto_calibrate(world_q_bone, earth_q_sensor,
                                         presentpostures::AutoCalibrationOptions<Scalar>{});
}
template presentpostures::AutoCalibrationEstimated presentpostures_check_auto_calibration(
    const std::vector<presentpostures::Quaterniond>&, const std::vector<presentpostures::Quaterniond>&);
