// A consumer of presentpostures::metrics (metrics.hpp needs nanoflann):
// the paper's large circle traced 2 cm too far out has a shape fit of 2 cm.
#include <cmath>
#include <cstdio>
#include <presentpostures/metrics.hpp>

int main() {
  using namespace presentpostures;
  const auto truth = circle_outline(0.5, 0.001);
  const auto trace = circle_outline(0.54, 0.001);
  const auto metrics = shape_metrics(trace, truth);
  if (!metrics) return 1;
  std::printf("presentpostures metrics consumer: shape fit %.4f m, coverage %.4f m\n",
              metrics->shape_fit.mean, metrics->shape_coverage.mean);
  return std::abs(metrics->shape_fit.mean - 0.02) < 1e-5 &&
                 std::abs(metrics->shape_coverage.mean - 0.02) < 1e-5
             ? 0
             : 1;
}
