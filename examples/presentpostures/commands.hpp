#pragma once

// Each subcommand lives in its own cmd_<name>.cpp and registers itself here.
// A command's callback throws presentpostures::InputError for bad input;
// main() turns that into exit status 2 and one line on stderr.

#include <CLI/CLI.hpp>

namespace presentpostures::cli {

void register_calibrate(CLI::App& app);
void register_info(CLI::App& app);
void register_kinect(CLI::App& app);
void register_listen(CLI::App& app);
void register_live(CLI::App& app);  ///< only with liblo (PRESENTPOSTURES_HAVE_OSC)
void register_metrics(CLI::App& app);
void register_pattern(CLI::App& app);
void register_receive(CLI::App& app);
void register_replay(CLI::App& app);
void register_send(CLI::App& app);
void register_send_kinect(CLI::App& app);  ///< only with liblo (PRESENTPOSTURES_HAVE_OSC)
void register_simulate(CLI::App& app);
void register_resample(CLI::App& app);
void register_sync(CLI::App& app);

}  // namespace presentpostures::cli
