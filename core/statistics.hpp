#pragma once
// Steady-state detection and error bars for time series; fluctuations about a mean profile.
#include <algorithm>
#include <cmath>
#include <numeric>
#include <span>
#include <vector>

namespace dem::stats {

struct Estimate {
  double mean = NAN, stderr_ = NAN;
};

// Mean and standard error from block averaging: the series is cut into `blocks` contiguous blocks
// (longer than the correlation time when the series is long enough); the error is the standard
// deviation of the block means over sqrt(blocks).
inline Estimate block_average(const std::vector<double>& x, std::size_t begin, int blocks = 8) {
  Estimate e;
  const std::size_t n = x.size() > begin ? x.size() - begin : 0;
  if (n == 0) return e;
  e.mean = std::accumulate(x.begin() + long(begin), x.end(), 0.0) / double(n);
  const std::size_t len = n / std::size_t(blocks);
  if (len == 0) return e;
  std::vector<double> means;
  for (int b = 0; b < blocks; ++b) {
    const auto s = x.begin() + long(begin + std::size_t(b) * len);
    means.push_back(std::accumulate(s, s + long(len), 0.0) / double(len));
  }
  const double m = std::accumulate(means.begin(), means.end(), 0.0) / double(blocks);
  double var = 0;
  for (double v : means)
    var += (v - m) * (v - m);
  e.stderr_ = std::sqrt(var / double(blocks - 1) / double(blocks));
  return e;
}

// Stationary from `begin` on: the means of the two halves agree within 3 combined standard errors
// (each half block-averaged), and the halves' standard errors are finite.
inline bool stationary(const std::vector<double>& x, std::size_t begin) {
  const std::size_t n = x.size() - begin;
  if (n < 32) return false;
  const std::vector<double> first(x.begin() + long(begin), x.begin() + long(begin + n / 2));
  const std::vector<double> second(x.begin() + long(begin + n / 2), x.end());
  const auto a = block_average(first, 0, 4), b = block_average(second, 0, 4);
  const double se = std::hypot(a.stderr_, b.stderr_);
  return std::isfinite(se) && std::abs(a.mean - b.mean) <= 3 * se + 1e-12 * std::abs(a.mean);
}

// The first sample at or after `earliest` (trying steps of a tenth of the rest, keeping at least
// 40% of it) from which every given series is stationary; -1 if none.
inline long steady_start(const std::vector<const std::vector<double>*>& series,
                         std::size_t earliest = 0) {
  if (series.empty() || series[0]->size() <= earliest) return -1;
  const std::size_t n = series[0]->size() - earliest;
  for (int tenth = 0; tenth <= 6; ++tenth) {
    const std::size_t begin = earliest + n * std::size_t(tenth) / 10;
    bool ok = true;
    for (const auto* s : series)
      ok = ok && stationary(*s, begin);
    if (ok) return long(begin);
  }
  return -1;
}

// Least-squares slope of y(x) and the coefficient of determination R^2 (linearity of a profile).
inline std::pair<double, double> linear_fit(const std::vector<double>& x,
                                            const std::vector<double>& y) {
  const double n = double(x.size());
  const double mx = std::accumulate(x.begin(), x.end(), 0.0) / n,
               my = std::accumulate(y.begin(), y.end(), 0.0) / n;
  double sxy = 0, sxx = 0, syy = 0;
  for (std::size_t k = 0; k < x.size(); ++k)
    sxy += (x[k] - mx) * (y[k] - my), sxx += (x[k] - mx) * (x[k] - mx),
        syy += (y[k] - my) * (y[k] - my);
  const double slope = sxy / sxx;
  return {slope, syy > 0 ? sxy * sxy / (sxx * syy) : 1.0};
}

// Which of `bins` equal bins of [z0, z1) holds z; heights outside count in the end bins.
inline std::size_t bin_of(double z, double z0, double z1, int bins) {
  return std::size_t(std::clamp(int((z - z0) / (z1 - z0) * bins), 0, bins - 1));
}

// Variance of u(z) about its local mean profile: in each of `bins` equal bins of [z0, z1) a
// straight line is fitted to the samples, and the squared residuals are pooled over the bins with
// n_b - 2 degrees of freedom each (the fit's two parameters), which makes it unbiased for noise of
// one variance about a profile that is linear within each bin. About each bin's mean instead, a
// shear profile of slope g adds (g w)^2 / 12 for bins of width w (the variance of a uniform
// spread of g w), and dividing by n_b leaves it low by 1/n_b (the mean took one degree of freedom).
// Samples outside [z0, z1) count in the end bins; bins of fewer than 3 samples are left out.
// Returns NAN if no bin holds 3.
inline double variance_about_local_lines(std::span<const double> z, std::span<const double> u,
                                         double z0, double z1, int bins) {
  const auto nb = std::size_t(bins);
  // Two passes, means then centred sums, so that a fast mean flow does not cancel away the
  // fluctuations' digits (slow viscous flow: velocity variance ~1e-9 against u^2 ~ 1e-4 m^2/s^2).
  std::vector<double> n(nb, 0), mz(nb, 0), mu(nb, 0);
  for (std::size_t k = 0; k < z.size(); ++k) {
    const auto b = bin_of(z[k], z0, z1, bins);
    n[b] += 1, mz[b] += z[k], mu[b] += u[k];
  }
  for (std::size_t b = 0; b < nb; ++b)
    if (n[b] > 0) mz[b] /= n[b], mu[b] /= n[b];
  std::vector<double> szz(nb, 0), szu(nb, 0), suu(nb, 0);
  for (std::size_t k = 0; k < z.size(); ++k) {
    const auto b = bin_of(z[k], z0, z1, bins);
    const double dz = z[k] - mz[b], du = u[k] - mu[b];
    szz[b] += dz * dz, szu[b] += dz * du, suu[b] += du * du;
  }
  double residual = 0, dof = 0;
  for (std::size_t b = 0; b < nb; ++b) {
    if (n[b] < 3) continue;
    residual += szz[b] > 0 ? suu[b] - szu[b] * szu[b] / szz[b] : suu[b];
    dof += n[b] - 2;
  }
  return dof > 0 ? residual / dof : NAN;
}

} // namespace dem::stats
