// Compiles the whole replay (scripts/header_tu.sh): Replay is not a template, but its member
// functions are generated only when used. Not inline: an unused inline function is never
// compiled to code, so the TU would time the front end only.
void presentpostures_check_replay(const std::string& path) {
  presentpostures::pipeline::Replay replay(path, presentpostures::pipeline::ReplayOptions{});
  replay.prepare();
  replay.run([](const presentpostures::pipeline::ReplayFrame&) {});
}
