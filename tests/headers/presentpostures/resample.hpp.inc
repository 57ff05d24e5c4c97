// Instantiates the header's main templates (scripts/header_tu.sh): batch resampling, both Scalars.
template class presentpostures::OrientationSeries<double>;
template class presentpostures::OrientationSeries<float>;
template <class Scalar>
std::size_t presentpostures_check_resample(const std::vector<presentpostures::OrientationSeries<Scalar>>& channels) {
  const auto grid = presentpostures::FrameGrid::from_rate(presentpostures::Nanoseconds(0), 30);
  return presentpostures::resample(grid, channels).frame_count;
}
template std::size_t presentpostures_check_resample(const std::vector<presentpostures::OrientationSeriesd>&);
template std::size_t presentpostures_check_resample(const std::vector<presentpostures::OrientationSeriesf>&);
