#include <exception>
#include <iostream>
#include <presentpostures/error.hpp>
#include <presentpostures/version.hpp>

#include "commands.hpp"
#include "output.hpp"

int main(int argc, char** argv) {
  CLI::App app{"presentpostures: fuse Kinect v2 skeletons with smartwatch IMU orientations"};
  app.set_version_flag("--version", presentpostures::version_string);
  app.require_subcommand(1);

  presentpostures::cli::register_calibrate(app);
  presentpostures::cli::register_evaluate(app);
  presentpostures::cli::register_info(app);
  presentpostures::cli::register_kinect(app);
  presentpostures::cli::register_listen(app);
#ifdef PRESENTPOSTURES_HAVE_OSC
  presentpostures::cli::register_live(app);
#endif
  presentpostures::cli::register_metrics(app);
  presentpostures::cli::register_pattern(app);
  presentpostures::cli::register_receive(app);
  presentpostures::cli::register_replay(app);
  presentpostures::cli::register_send(app);
#ifdef PRESENTPOSTURES_HAVE_OSC
  presentpostures::cli::register_send_kinect(app);
#endif
  presentpostures::cli::register_simulate(app);
  presentpostures::cli::register_resample(app);
  presentpostures::cli::register_sync(app);

  try {
    app.parse(argc, argv);
    // A full disk or closed stdout is an error, not a silent success.
    presentpostures::cli::check_stdout();
    if (std::fclose(stdout) != 0) throw std::runtime_error("writing to standard output failed");
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "presentpostures: " << e.what() << " (see --help)\n";
    return 2;
  } catch (const presentpostures::InputError& e) {
    std::cerr << "presentpostures: " << e.what() << '\n';
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "presentpostures: error: " << e.what() << '\n';
    return 1;
  }
  return 0;
}
