#pragma once
// Steady-state detection and error bars for time series.
#include <algorithm>
#include <cmath>
#include <numeric>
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

} // namespace dem::stats
