// Instantiates the header's main templates (scripts/header_tu.sh); not inline, so that its
// code is generated too.
bool presentpostures_check_pattern(const std::vector<presentpostures::Point3<double>>& points) {
  const auto board = presentpostures::paper_board_pattern<double>();
  return presentpostures::fit_plane(points).has_value() && !board.shapes.empty();
}
