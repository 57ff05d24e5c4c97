// Instantiates the header's main templates (scripts/header_tu.sh).
template class presentpostures::NearestNeighbourIndex<double, 2>;
template class presentpostures::NearestNeighbourIndex<double, 3>;
template class presentpostures::NearestNeighbourIndex<float, 2>;
template class presentpostures::StreamingShapeMetrics<double, 2>;
template <class Scalar>
bool presentpostures_check_metrics(const presentpostures::PointSet<Scalar, 2>& trace,
                                   const presentpostures::PointSet<Scalar, 2>& truth) {
  return presentpostures::shape_metrics(trace, truth).has_value();
}
template bool presentpostures_check_metrics(const presentpostures::PointSet<double, 2>&,
                                            const presentpostures::PointSet<double, 2>&);
template bool presentpostures_check_metrics(const presentpostures::PointSet<float, 2>&,
                                            const presentpostures::PointSet<float, 2>&);
