#pragma once
// A uniform cell grid over the box. Particles are sorted by cell (row-major, x fastest) so that
// neighbours are near in memory; the grid keeps, per cell, the range of sorted slots it holds.
#include "core/box.hpp"
#include "core/error.hpp"
#include "core/particles.hpp"
#include <algorithm>
#include <array>
#include <utility>
#include <vector>

namespace dem {

template <std::floating_point T>
class CellList {
public:
  using index = index_t<T>;

  // Cells at least `range` wide, so every pair within range is in adjacent cells. Periodic axes
  // need >= 2 cells: then the minimum image of any pair within range is unique.
  void setup(const Box<T>& box, T range) {
    for (int a = 0; a < 3; ++a) {
      const T L = box.length(a);
      int n = static_cast<int>(std::floor(L / range));
      if (box.periodic[a] && n < 2)
        throw InputError(fmt::format(
            "box length along {} = {:.6g} m is smaller than two cells of the pair-list range "
            "{:.6g} m; allowed: length >= {:.6g} m (enlarge the box or reduce skin/gap_max)",
            "xyz"[a], L, range, 2 * range));
      n_[a] = std::max(n, 1);
      inv_size_[a] = T(n_[a]) / L;
    }
    lower_ = box.lower;
    periodic_ = box.periodic;
  }

  int cell_count() const { return n_[0] * n_[1] * n_[2]; }
  std::array<int, 3> dims() const { return n_; }

  int cell_of(T x, T y, T z) const {
    const T c[3] = {x, y, z};
    int k[3];
    for (int a = 0; a < 3; ++a)
      k[a] = std::clamp(static_cast<int>((c[a] - lower_[a]) * inv_size_[a]), 0, n_[a] - 1);
    return k[0] + n_[0] * (k[1] + n_[1] * k[2]);
  }

  // Counting sort by cell: returns order (new slot k holds old slot order[k]) and fills the
  // per-cell start offsets for the sorted order.
  std::vector<index> sort(const Particles<T>& p) {
    const std::size_t n = p.size();
    cell_.resize(n);
    start_.assign(static_cast<std::size_t>(cell_count()) + 1, 0);
    for (std::size_t k = 0; k < n; ++k) {
      cell_[k] = cell_of(p.x[k], p.y[k], p.z[k]);
      ++start_[static_cast<std::size_t>(cell_[k]) + 1];
    }
    for (std::size_t c = 1; c < start_.size(); ++c)
      start_[c] += start_[c - 1];
    std::vector<index> order(n);
    std::vector<index> fill(start_.begin(), start_.end() - 1);
    for (std::size_t k = 0; k < n; ++k)
      order[static_cast<std::size_t>(fill[cell_[k]]++)] = index(k);
    return order;
  }

  index begin(int c) const { return start_[static_cast<std::size_t>(c)]; }
  index end(int c) const { return start_[static_cast<std::size_t>(c) + 1]; }

  // A run of consecutive sorted slots: [first, second).
  using Run = std::pair<index, index>;
  static constexpr std::size_t max_runs = 27;

  // The slots of the distinct cells adjacent to c (itself included) as runs of consecutive
  // slots, in increasing order: a row of three cells along x is one run (x is fastest). With 2
  // cells on a periodic axis the -1 and +1 neighbours coincide and appear once. Returns the count.
  std::size_t neighbour_runs(int c, std::array<Run, max_runs>& out) const {
    const int k[3] = {c % n_[0], (c / n_[0]) % n_[1], c / (n_[0] * n_[1])};
    int near[3][3], count[3];
    for (int a = 0; a < 3; ++a)
      count[a] = neighbours_along(a, k[a], near[a]);
    std::size_t runs = 0;
    for (int iz = 0; iz < count[2]; ++iz)
      for (int iy = 0; iy < count[1]; ++iy) {
        const int row = n_[0] * (near[1][iy] + n_[1] * near[2][iz]);
        for (int ix = 0; ix < count[0]; ++ix) {
          const int cell = row + near[0][ix];
          if (runs && out[runs - 1].second == begin(cell))
            out[runs - 1].second = end(cell); // adjacent slots (empty cells between are empty)
          else
            out[runs++] = {begin(cell), end(cell)};
        }
      }
    return runs;
  }

private:
  // The distinct cell coordinates k-1, k, k+1 along axis a (wrapped on a periodic axis, dropped
  // outside a bounded one), in increasing order; returns their count.
  int neighbours_along(int a, int k, int (&out)[3]) const {
    int m = 0;
    for (int d = -1; d <= 1; ++d) {
      int q = k + d;
      if (q < 0 || q >= n_[a]) {
        if (!periodic_[a]) continue;
        q = (q + n_[a]) % n_[a];
      }
      // Inserted in order, once (with 2 cells k-1 and k+1 wrap to the same one; a periodic axis
      // has at least 2, and a bounded one with 1 keeps only k). By hand: GCC
      // 12 warned of an out-of-bounds heap step inside std::sort of these three (it cannot occur).
      int at = m;
      while (at > 0 && out[at - 1] > q)
        --at;
      if (at > 0 && out[at - 1] == q) continue;
      for (int s = m; s > at; --s)
        out[s] = out[s - 1];
      out[at] = q, ++m;
    }
    return m;
  }

  std::array<int, 3> n_{1, 1, 1};
  std::array<T, 3> inv_size_{1, 1, 1}, lower_{0, 0, 0};
  std::array<bool, 3> periodic_{false, false, false};
  std::vector<int> cell_;
  std::vector<index> start_;
};

} // namespace dem
