#pragma once
// Verlet pair list (i < j in storage order) with a skin, and the particle-plane list beside it:
// when to rebuild them and how (sort by cell, search, carry the history over). Each entry carries
// a 3-component history (the tangential spring); a rebuild carries it to the same pair of stable
// ids (CarriedHistory), so it survives every re-ordering of the particles.
#include "core/carried_history.hpp"
#include "core/cell_list.hpp"
#include "core/pair_search.hpp"
#include "core/plane.hpp"
#include <algorithm>
#include <array>
#include <cstdint>
#include <omp.h>
#include <span>
#include <stdexcept>
#include <vector>

namespace dem {

template <std::floating_point T>
class NeighborList {
public:
  using index = index_t<T>;

  Interactions<T> pairs, planes;

  // range: the largest surface gap at which any model acts (0 for contact-only models).
  void configure(T range, T skin, int n_materials) {
    gap_range_ = range, skin_ = skin, n_materials_ = n_materials;
  }
  template <class F>
  void for_each_array(F&& f) {
    pairs.for_each_array(f), planes.for_each_array(f);
    f(x0_), f(y0_), f(z0_);
  }
  T skin() const { return skin_; }
  T gap_range() const { return gap_range_; }
  std::int64_t rebuild_count() const { return rebuilds_; }
  const CellList<T>& cells() const { return cells_; }

  // Cell width: the longest centre distance a listed pair can have.
  static T cell_range(T r_max, T gap_range, T skin) { return 2 * r_max + gap_range + skin; }

  // Largest squared displacement of particles [begin, end) since the last rebuild (0 if the list
  // was not built for these particles): above (skin/2)^2 a pair may have come within range
  // unseen. Over restrict pointers, which GCC vectorises.
  T max_displacement2(const Particles<T>& p, std::size_t begin, std::size_t end) const {
    if (!built_for(p)) return 0;
    const T* __restrict x = p.x.data(), * __restrict y = p.y.data(), * __restrict z = p.z.data();
    const T* __restrict x0 = x0_.data(), * __restrict y0 = y0_.data(), * __restrict z0 = z0_.data();
    T m = 0;
#pragma omp simd reduction(max : m)
    for (std::size_t k = begin; k < end; ++k) {
      const T dx = x[k] - x0[k], dy = y[k] - y0[k], dz = z[k] - z0[k];
      m = std::max(m, dx * dx + dy * dy + dz * dz);
    }
    return m;
  }
  bool built_for(const Particles<T>& p) const { return x0_.size() == p.size(); }
  bool exceeds_skin(T max_displacement2) const { return max_displacement2 > skin_ * skin_ / 4; }
  bool needs_rebuild(const Particles<T>& p) const {
    return !built_for(p) || exceeds_skin(max_displacement2(p, 0, p.size()));
  }

  // Wraps positions into the box, sorts particles by cell, rebuilds both lists and carries the
  // history over. Particles of the same rigid body never interact.
  void rebuild(Particles<T>& p, const Box<T>& box, std::span<const Plane<T>> walls) {
    const std::size_t n = p.size();
    for (std::size_t k = 0; k < n; ++k)
      p.x[k] = box.wrap(p.x[k], 0), p.y[k] = box.wrap(p.y[k], 1), p.z[k] = box.wrap(p.z[k], 2);
    const T r_max = n ? *std::max_element(p.radius.begin(), p.radius.end()) : T(0);
    // The old lists' slots are those of these particles (Particles only appends between builds).
    if (pairs.first.size() > n + 1 || planes.first.size() > n + 1)
      throw std::logic_error("NeighborList::rebuild: the lists hold more particles than there are");
    pair_history_.take(pairs, p.id, true), plane_history_.take(planes, p.id, false);
    cells_.setup(box, cell_range(r_max, gap_range_, skin_));
    p.permute(cells_.sort(p));

    // The new lists are built in the old ones' storage (reused, not freed and allocated afresh,
    // which cost page faults and zeroing at every rebuild: perf, ~15%).
    build_pairs(p, box);
    build_planes(p, walls);
    pair_history_.give(pairs, p.id, true), plane_history_.give(planes, p.id, false);

    x0_ = p.x, y0_ = p.y, z0_ = p.z;
    ++rebuilds_;
  }

private:
  void build_pairs(const Particles<T>& p, const Box<T>& box) {
    const int n_cells = cells_.cell_count();
    const int threads = omp_get_max_threads();
    // Chunks of consecutive cells holding ~128 particles, split among threads by a static
    // schedule: contiguous, ordered chunks per thread, so concatenating the per-thread lists in
    // thread order gives the same list for any thread count.
    const int cells_per_chunk =
        std::max(1, int(128 * std::size_t(n_cells) / std::max<std::size_t>(p.size(), 1)));
    const int n_chunks = (n_cells + cells_per_chunk - 1) / cells_per_chunk;
    auto& part = thread_parts_;
    part.resize(static_cast<std::size_t>(threads));
#pragma omp parallel num_threads(threads)
    {
      // Per thread (a local, not a shared variable): the pushes below store to memory, after which
      // the compiler would reload every array address and 1/L of anything it cannot prove private.
      const PairSearch<T> search(p, box, gap_range_ + skin_);
      auto& mine = part[static_cast<std::size_t>(omp_get_thread_num())];
      mine.clear();
      std::array<typename PairSearch<T>::Entries, 2> chunk; // near, far
      std::array<typename CellList<T>::Run, CellList<T>::max_runs> runs{};
#pragma omp for schedule(static)
      for (int m = 0; m < n_chunks; ++m) {
        chunk[0].clear(), chunk[1].clear();
        for (int c = m * cells_per_chunk; c < std::min(n_cells, (m + 1) * cells_per_chunk); ++c) {
          const std::size_t nr = cells_.neighbour_runs(c, runs);
          // Each pair once, as (i, j > i); runs wholly before i are skipped.
          for (index i = cells_.begin(c); i < cells_.end(c); ++i)
            for (std::size_t r = 0; r < nr; ++r)
              if (runs[r].second > i + 1)
                search.scan(i, std::max<index>(runs[r].first, i + 1), runs[r].second, chunk[0],
                            chunk[1]);
        }
        for (const auto& entries : chunk)
          mine.insert(mine.end(), entries.begin(), entries.end());
      }
    }
    pairs.clear();
    for (const auto& t : part)
      pairs.append(std::span(t));
    pairs.finish(p.size(), true);
    label(pairs, p, [&](std::size_t j) { return p.material[j]; });
  }

  // Each entry's material-pair type (none with one material); b_material(b) gives side b's.
  template <class Partner>
  void label(Interactions<T>& list, const Particles<T>& p, Partner b_material) const {
    list.type.resize(n_materials_ > 1 ? list.size() : 0);
#pragma omp parallel for schedule(static)
    for (std::size_t q = 0; q < list.type.size(); ++q)
      list.type[q] =
          p.material[std::size_t(list.a[q])] * n_materials_ + b_material(std::size_t(list.b[q]));
  }

  // One chunk: the entries touching their plane, then the others (one scan into two buffers, as
  // build_pairs does per chunk).
  void build_planes(const Particles<T>& p, std::span<const Plane<T>> walls) {
    std::array<std::vector<std::pair<index, index>>, 2> part; // near, far
    for (std::size_t k = 0; k < p.size(); ++k)
      for (std::size_t w = 0; w < walls.size(); ++w) {
        const auto& pl = walls[w];
        const T d = (p.x[k] - pl.point[0]) * pl.normal[0] + (p.y[k] - pl.point[1]) * pl.normal[1] +
                    (p.z[k] - pl.point[2]) * pl.normal[2];
        if (d < p.radius[k] + gap_range_ + skin_)
          part[d < p.radius[k] ? 0 : 1].emplace_back(index(k), index(w));
      }
    planes.clear();
    for (const auto& entries : part)
      planes.append(std::span(entries));
    planes.finish(p.size(), false);
    label(planes, p, [&](std::size_t w) { return index(walls[w].material); });
  }

  CellList<T> cells_;
  T gap_range_ = 0, skin_ = 0;
  int n_materials_ = 1;
  std::int64_t rebuilds_ = 0;
  std::vector<T> x0_, y0_, z0_;
  CarriedHistory<T> pair_history_, plane_history_; // storage of rebuild's carry-over
  // Per-thread entries of build_pairs, in the list's 32-bit indices (the search's are 64-bit in
  // double: 8 B more per listed pair held between rebuilds).
  using ListIndex = typename Interactions<T>::index;
  std::vector<std::vector<std::pair<ListIndex, ListIndex>>> thread_parts_;
};

} // namespace dem
