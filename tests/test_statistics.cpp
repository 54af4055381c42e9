// The measurement statistics of core/statistics.hpp against samples of known distribution.
#include "core/statistics.hpp"
#include "relative.hpp"

#include <cmath>
#include <doctest/doctest.h>
#include <random>
#include <vector>

using dem::stats::variance_about_local_lines;

namespace {
// Samples u = u0 + g z + noise of standard deviation s, z uniform in [0, 1).
struct ShearSamples {
  std::vector<double> z, u;
  ShearSamples(std::size_t n, double u0, double g, double s, std::mt19937_64& rng) {
    std::uniform_real_distribution<double> at(0, 1);
    std::normal_distribution<double> noise(0, s);
    for (std::size_t k = 0; k < n; ++k)
      z.push_back(at(rng)), u.push_back(u0 + g * z.back() + noise(rng));
  }
};
} // namespace

TEST_CASE("a linear shear profile with noise: the variance about local lines is the noise's") {
  std::mt19937_64 rng(7);
  // 20 bins of width w = 0.05 and a slope g with (g w)^2 / 12 = 4 s^2: about each bin's mean
  // the estimate would be 5 s^2, five times the noise's variance.
  const double s = 1e-3, g = std::sqrt(48.0) * s / 0.05;
  // A mean flow 1e3 times the noise, as in a slow viscous run: the sums must not cancel it.
  const ShearSamples x(200000, 1.0, g, s, rng);
  // Relative standard error of a variance from ~2e5 degrees of freedom: sqrt(2 / 2e5) = 0.32%;
  // 5 of them: 1.6%.
  CHECK(variance_about_local_lines(x.z, x.u, 0, 1, 20) == dem_test::within(s * s, 0.016));
}

TEST_CASE("few samples per bin: the n_b - 2 degrees of freedom keep the estimate unbiased") {
  std::mt19937_64 rng(11);
  // 4000 draws of 20 bins with ~5 samples each. Dividing by n_b instead would give ~(5 - 2) / 5
  // of the variance; the mean over draws has relative standard error sqrt(2 / (4000 * ~60)) =
  // 0.29% (bins that draw fewer than 3 samples are left out, so ~60 dof per draw, not 60 exactly);
  // 5 of them: 1.5%.
  double sum = 0;
  const int draws = 4000;
  for (int k = 0; k < draws; ++k) {
    const ShearSamples x(100, 0.0, 3.0, 1.0, rng);
    sum += variance_about_local_lines(x.z, x.u, 0, 1, 20);
  }
  CHECK(sum / draws == dem_test::within(1.0, 0.015));
}

TEST_CASE("bins of fewer than 3 samples are left out; none of 3 or more gives NAN") {
  // Bin 0 holds three samples on the line u = z plus residuals +1, -2, +1 (they sum to zero and
  // are orthogonal to z, so the fitted line is u = z): variance (1 + 4 + 1) / (3 - 2) = 6. Bin 1
  // holds two samples, which a line fits exactly and which carry no degree of freedom.
  const std::vector<double> z{0.1, 0.2, 0.3, 0.6, 0.7}, u{1.1, -1.8, 1.3, 5, -5};
  CHECK(variance_about_local_lines(z, u, 0, 1, 2) == dem_test::within(6.0, 1e-12));
  CHECK(std::isnan(variance_about_local_lines(std::vector<double>{0.6, 0.7},
                                              std::vector<double>{1, 2}, 0, 1, 2)));
}
