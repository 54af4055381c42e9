#pragma once
// Sums over particles in a fixed order: fixed-size blocks summed in parallel, then the block sums
// in block order. The result is the same for any thread count (bit-identical reruns).
#include "core/parallel.hpp"
#include <algorithm>
#include <cstddef>
#include <vector>

namespace dem {

inline constexpr std::size_t reduce_block = 2048;

// f(k, acc) adds particle k's contribution into acc (an array-like of `width` doubles).
template <class F>
std::vector<double> blocked_sum(std::size_t n, std::size_t width, F&& f) {
  const std::size_t blocks = (n + reduce_block - 1) / reduce_block;
  std::vector<double> part(blocks * width, 0.0), total(width, 0.0);
  parallel_for(blocks, [&](std::size_t b) {
    double* acc = part.data() + b * width;
    for (std::size_t k = b * reduce_block; k < std::min(n, (b + 1) * reduce_block); ++k)
      f(k, acc);
  });
  for (std::size_t b = 0; b < blocks; ++b)
    for (std::size_t w = 0; w < width; ++w)
      total[w] += part[b * width + w];
  return total;
}

} // namespace dem
