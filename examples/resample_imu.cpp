// Resamples a real IMU recording (eqs. 5-6): the BROAD trial's 285.7 Hz
// optical orientation is thinned to an irregular ~30 Hz stream, as a watch
// would deliver it, and slerp-resampled back onto the original 3.5 ms grid;
// the frames are compared with the optical truth that was left out.
//
//   resample_imu [BROAD.csv]   (default: tests/data/broad_07_fast_rotation_B.csv)
//
// Prints the number of frames and the error statistics in degrees.

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/resample.hpp>
#include <random>
#include <string>
#include <vector>

namespace pp = presentpostures;
using pp::Nanoseconds;

int main(int argc, char** argv) {
  const std::string path = argc > 1 ? argv[1] : "tests/data/broad_07_fast_rotation_B.csv";
  std::ifstream file(path);
  if (!file) return std::fprintf(stderr, "resample_imu: cannot open %s\n", path.c_str()), 2;

  // The recording: t_ms and the optical quaternion opt_qw..opt_qz (nan while the target is lost).
  std::vector<Nanoseconds> times;
  std::vector<pp::Quaterniond> truth;
  try {
    pp::io::CsvReader csv(file, path);
    csv.read_header();
    const std::size_t t = csv.column("t_ms"), w = csv.column("opt_qw"), x = csv.column("opt_qx"),
                      y = csv.column("opt_qy"), z = csv.column("opt_qz");
    while (csv.next_row()) {
      times.push_back(csv.milliseconds(t));
      truth.push_back(pp::from_wxyz(csv.number(w), csv.number(x), csv.number(y), csv.number(z)));
    }
  } catch (const pp::InputError& error) {
    std::fprintf(stderr, "resample_imu: %s\n", error.what());
    return 2;
  }

  // A watch-like stream: every 8th to 11th sample (seeded), NaN rows refused and counted by push().
  pp::OrientationSeriesd watch;
  std::mt19937_64 random(7);
  std::uniform_int_distribution<std::size_t> step(8, 11);
  for (std::size_t i = 0; i < times.size(); i += step(random)) watch.push(times[i], truth[i]);
  std::printf("%s: %zu samples; kept %zu as a ~30 Hz stream (%zu NaN refused)\n", path.c_str(), times.size(),
              watch.size(), watch.counts().not_finite);

  // Back onto the recording's grid: t_k = 0 + k * 3.5 ms (eq. 5), the single-channel overload.
  const pp::FrameGrid grid(Nanoseconds(0), std::chrono::microseconds(3500));
  const pp::ResampledFramesd frames = pp::resample(grid, watch);

  std::vector<double> error_deg;
  for (std::size_t k = 0; k < frames.frame_count; ++k) {
    if (frames.status_at(k, 0) != pp::FrameStatus::valid) continue;
    const auto i = static_cast<std::size_t>(frames.time(k) / std::chrono::microseconds(3500));
    if (i >= truth.size() || times[i] != frames.time(k) ||
        pp::check_quaternion(truth[i]) != pp::QuaternionProblem::none)
      continue;  // no truth at this frame (optical dropout)
    error_deg.push_back(pp::to_degrees(pp::angular_distance(frames.at(k, 0), truth[i].normalized())));
  }
  if (error_deg.empty()) return std::fprintf(stderr, "resample_imu: no frame to compare\n"), 1;
  std::sort(error_deg.begin(), error_deg.end());
  double sum = 0;
  for (const double e : error_deg) sum += e;
  const auto at = [&](double p) {
    return error_deg[static_cast<std::size_t>(p * double(error_deg.size() - 1))];
  };
  std::printf("%zu frames on the 3.5 ms grid, %zu compared with the optical truth\n", frames.frame_count,
              error_deg.size());
  std::printf("error [deg]: mean %.2f  median %.2f  p95 %.2f  max %.2f\n", sum / double(error_deg.size()),
              at(0.5), at(0.95), error_deg.back());
  return 0;
}
