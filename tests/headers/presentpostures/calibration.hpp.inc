// Instantiates the header's main templates (scripts/header_tu.sh); not inline, so that its
// code is generated too.
template class presentpostures::CalibratedSensor<double>;
template class presentpostures::CalibratedSensor<float>;
presentpostures::OffsetEstimate<double> presentpostures_check_calibration(
    const std::vector<presentpostures::Quaterniond>& window) {
  return presentpostures::estimate_coordinate_offset(window, presentpostures::CalibrationOptions<double>{});
}
