// The main job end to end: `presentpostures replay SESSION --setup KW --out DIR`
// on a 10-minute simulated session (`simulate --seed 5 --setting 1
// --duration-s 600`), run as a child process, against the same replay
// without output files in this process, and the output writers alone.
//
// BM_ReplayCommand: the command's CPU time (user + system of the child,
// getrusage RUSAGE_CHILDREN); realtime_per_cpu_s = session seconds per CPU
// second (issue 19's target: at least 1000).
// BM_ReplayPipeline: pipeline::Replay with the KW setup, no files: what the
// command costs without its outputs.
// BM_OutputWriters: the trace CSV and the BVH of the same number of frames
// (25-bone Kinect skeleton) written to files, with poses made up front: the
// cost of the outputs alone (target: at most the pipeline's).

#include <benchmark/benchmark.h>
#include <fcntl.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <presentpostures/io/bvh.hpp>
#include <presentpostures/io/csv.hpp>
#include <presentpostures/pipeline/replay.hpp>
#include <presentpostures/skeleton.hpp>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

extern char** environ;

namespace {

using namespace presentpostures;

constexpr int session_seconds = 600;
const std::filesystem::path work_dir =
    std::filesystem::temp_directory_path() / "presentpostures_bench_command";

/// Runs the CLI with `args`; returns the child's CPU seconds (user + system). Throws when it fails.
double run_cli(std::vector<std::string> args) {
  args.insert(args.begin(), PRESENTPOSTURES_CLI);
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  rusage before{}, after{};
  getrusage(RUSAGE_CHILDREN, &before);
  pid_t pid = 0;
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
  const int spawned = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (spawned != 0) throw std::runtime_error("cannot start " + args[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) throw std::runtime_error(args[1] + " failed");
  getrusage(RUSAGE_CHILDREN, &after);
  const auto seconds = [](const timeval& t) {
    return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec);
  };
  return seconds(after.ru_utime) - seconds(before.ru_utime) + seconds(after.ru_stime) -
         seconds(before.ru_stime);
}

std::string session() {
  const std::string path = (work_dir / "s600_seed5_setting1.xdf").string();
  if (std::filesystem::exists(path)) return path;
  std::filesystem::create_directories(work_dir);
  run_cli({"simulate", "--seed", "5", "--setting", "1", "--duration-s", std::to_string(session_seconds), "-o",
           path + ".part", "--truth", (work_dir / "truth.csv").string()});
  std::filesystem::rename(path + ".part", path);
  return path;
}

void BM_ReplayCommand(benchmark::State& state) {
  const std::string path = session();
  const std::string out = (work_dir / "out").string();
  double cpu = 0;
  for (auto _ : state) {
    const double seconds = run_cli({"replay", path, "--setup", "KW", "--out", out});
    state.SetIterationTime(seconds);
    cpu += seconds;
  }
  const double iterations = static_cast<double>(state.iterations());
  state.counters["cpu_s"] = cpu / iterations;
  state.counters["realtime_per_cpu_s"] = session_seconds * iterations / cpu;
  state.counters["bvh_mb"] = static_cast<double>(std::filesystem::file_size(out + "/motion_KW.bvh")) / 1e6;
}

void BM_ReplayPipeline(benchmark::State& state) {
  const std::string path = session();
  pipeline::ReplayOptions options;
  options.setups = {Setup::KW};
  std::size_t frames = 0;
  for (auto _ : state) {
    pipeline::Replay replay(path, options);
    replay.prepare();
    replay.run([&](const pipeline::ReplayFrame& frame) {
      benchmark::DoNotOptimize(frame.trace.data());
      ++frames;
    });
  }
  state.counters["frames"] = static_cast<double>(frames) / static_cast<double>(state.iterations());
  state.counters["realtime_per_cpu_s"] = benchmark::Counter(
      session_seconds * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

void BM_OutputWriters(benchmark::State& state) {
  const std::size_t frames = session_seconds * 100;  // 10 ms frames
  const auto skeleton = kinect_v2::skeleton<double>();
  std::mt19937_64 rng(5);
  std::normal_distribution<double> normal;
  // Slowly turning bones and a wandering root, as in a replay.
  std::vector<Quaterniond> q(skeleton.size(), Quaterniond::Identity());
  std::vector<std::vector<Quaterniond>> poses;
  std::vector<Eigen::Vector3d> roots;
  Eigen::Vector3d root(0.1, 0.9, 2.5);
  for (std::size_t f = 0; f < frames; ++f) {
    for (auto& bone : q) {
      const Eigen::Vector3d w(normal(rng), normal(rng), normal(rng));
      bone = (bone * Quaterniond(Eigen::AngleAxisd(0.02 * w.norm(), w.normalized()))).normalized();
    }
    root += 0.001 * Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    poses.push_back(q);
    roots.push_back(root);
  }
  std::filesystem::create_directories(work_dir);
  for (auto _ : state) {
    std::ofstream csv_file(work_dir / "writers_trace.csv"), bvh_file(work_dir / "writers_motion.bvh");
    io::CsvWriter csv(csv_file);
    csv.field("t_ms").field("x").field("y").field("z").end_row();
    io::BvhWriter<double> bvh(bvh_file, skeleton, frames, Nanoseconds(10'000'000));
    for (std::size_t f = 0; f < frames; ++f) {
      csv.milliseconds(Nanoseconds(static_cast<std::int64_t>(f) * 10'000'000));
      csv.number(roots[f].x()).number(roots[f].y()).number(roots[f].z()).end_row();
      bvh.write_frame(roots[f], poses[f]);
    }
    csv.flush();
    bvh.finish();
  }
  state.counters["realtime_per_cpu_s"] = benchmark::Counter(
      session_seconds * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK(BM_ReplayCommand)->UseManualTime()->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_ReplayPipeline)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_OutputWriters)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK_MAIN();
