// Instantiates the header's main templates (scripts/header_tu.sh); not inline, so that its
// code is generated too.
bool presentpostures_check_clock(const std::vector<presentpostures::ClockPacket>& packets) {
  return presentpostures::estimate_start_time(packets).has_value();
}
