#pragma once

/// A seeded random source whose output is the same on every platform:
/// std::mt19937_64 is fully specified by the standard, but the standard's
/// distributions are not, so uniform and normal variates are derived here
/// from its raw output. The simulator's "same seed, same bytes" rests on it.

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <random>

namespace presentpostures::sim {

class Random {
 public:
  explicit Random(std::uint64_t seed) : engine_(seed) {}

  /// Uniform in [0, 1), 53 random bits.
  double uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double uniform(double low, double high) { return low + (high - low) * uniform(); }

  /// Standard normal (Box-Muller, both variates used).
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u = 0;
    while (u <= 0) u = uniform();
    const double v = uniform();
    const double radius = std::sqrt(-2 * std::log(u));
    constexpr double two_pi = 6.283185307179586476925286766559;
    spare_ = radius * std::sin(two_pi * v);
    has_spare_ = true;
    return radius * std::cos(two_pi * v);
  }
  double normal(double mean, double sigma) { return mean + sigma * normal(); }

  /// Three independent normal variates (mean 0), drawn in a fixed order: z,
  /// y, then x. A constructor call `Vector3d(normal(), normal(), normal())`
  /// leaves the order to the compiler (GCC draws z first, Clang x first), so
  /// its sessions would differ between compilers; z first keeps GCC's.
  Eigen::Vector3d normal_vector(double sigma) {
    const double z = normal(0, sigma);
    const double y = normal(0, sigma);
    const double x = normal(0, sigma);
    return Eigen::Vector3d(x, y, z);
  }

  /// Exponential with the given mean.
  double exponential(double mean) {
    double u = 0;
    while (u <= 0) u = uniform();
    return -mean * std::log(u);
  }

  bool chance(double probability) { return uniform() < probability; }

  /// 64 raw random bits (for seeding another model).
  std::uint64_t bits() { return engine_(); }

  /// An independent stream for a sub-model, so that adding draws to one
  /// model does not change another's numbers.
  Random fork(std::uint64_t salt) { return Random(engine_() ^ (salt * 0x9E3779B97F4A7C15ull)); }

 private:
  std::mt19937_64 engine_;
  double spare_ = 0;
  bool has_spare_ = false;
};

}  // namespace presentpostures::sim
