// Cost of the calibration building blocks: eq. (1) per sample and a
// Markley window average, so users know what a calibration window costs.
#include <benchmark/benchmark.h>

#include <presentpostures/calibration.hpp>
#include <random>
#include <vector>

namespace {

template <class Scalar>
std::vector<presentpostures::Quaternion<Scalar>> random_quaternions(std::size_t count) {
  std::mt19937_64 rng(42);
  std::normal_distribution<Scalar> normal;
  std::vector<presentpostures::Quaternion<Scalar>> out(count);
  for (auto& q : out) q = presentpostures::Quaternion<Scalar>(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
  return out;
}

template <class Scalar>
void BM_Eq1PerSample(benchmark::State& state) {
  const auto samples = random_quaternions<Scalar>(4096);
  const presentpostures::CalibratedSensor<Scalar> sensor(samples[0], samples[1]);
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(sensor.world_q_bone(samples[i++ & 4095]));
  }
  state.counters["samples_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

template <class Scalar>
void BM_MarkleyAverage(benchmark::State& state) {
  const auto samples = random_quaternions<Scalar>(static_cast<std::size_t>(state.range(0)));
  for (auto _ : state) {
    benchmark::DoNotOptimize(presentpostures::average_orientations(samples));
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

}  // namespace

BENCHMARK_TEMPLATE(BM_Eq1PerSample, float);
BENCHMARK_TEMPLATE(BM_Eq1PerSample, double);
BENCHMARK_TEMPLATE(BM_MarkleyAverage, float)->Arg(100)->Arg(1000);
BENCHMARK_TEMPLATE(BM_MarkleyAverage, double)->Arg(100)->Arg(1000);
BENCHMARK_MAIN();
