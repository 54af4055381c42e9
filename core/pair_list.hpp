#pragma once
// Verlet pair list (i < j in storage order) with a skin, and the particle-plane list beside it.
// Each entry carries a 3-component history (the tangential spring) keyed by stable ids, so the
// history survives every rebuild and every re-ordering of the particles by cell.
#include "core/cell_list.hpp"
#include "core/pair_search.hpp"
#include "core/plane.hpp"
#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <fmt/format.h>
#include <limits>
#include <omp.h>
#include <span>
#include <stdexcept>
#include <vector>

namespace dem {

// Stable key of a pair of ids, independent of storage order; planes use the code -(k+1).
inline std::uint64_t pair_key(std::int64_t a, std::int64_t b) {
  if (b >= 0 && b < a) std::swap(a, b);
  return (static_cast<std::uint64_t>(a) << 32) | static_cast<std::uint32_t>(b);
}

// Entries (particle pairs or particle-plane pairs) with history; a or b index the partner.
// NeighborList builds them in chunks of consecutive cells; each chunk holds its entries in contact
// at the rebuild ("near") and then the rest ("far"), both sorted by a. Contacts last many steps,
// so most blocks of a far part hold no contact, and the pair stage skips the model for a block
// with no entry in its range; a particle's entries stay within its chunk, close in memory.
template <std::floating_point T>
struct Interactions {
  using index = simd::list_index;
  std::vector<index> a, b; // storage index of i, and of j (or the plane index)
  std::vector<index> type; // material-pair index: mat_a * n_materials + mat_b
  std::vector<std::uint64_t> key;
  std::vector<std::uint8_t> a_is_low; // 1 if id(a) < id(b): history is oriented from a to b
  std::vector<T> hx, hy, hz;          // history, zero for an entry not in contact
  // The entries of particle p, as side a and (in a pair list) as side b, in increasing order:
  // incident[first[p] .. first[p+1]), each coded 2q + side (side 1: b). One range per particle:
  // the per-particle sum runs one loop with one mispredicted exit (each further range per
  // particle, such as a separate b-side range, costs another).
  std::vector<index> first, incident;
  // Which build this is: a new value at every finish() and restore (changed()), so data kept per
  // entry elsewhere (the pair stage's zero lanes) can tell whether it still applies; 0: none.
  std::uint64_t generation = 0;

  std::size_t size() const { return a.size(); }
  void changed() {
    static std::atomic<std::uint64_t> counter{0};
    generation = ++counter;
  }
  // Every array, for checkpoints: a restored list is the list, not a rebuild of it.
  template <class F>
  void for_each_array(F&& f) {
    f(a), f(b), f(type), f(key), f(a_is_low), f(hx), f(hy), f(hz), f(first), f(incident);
  }
  // Visits the entries of particle k in increasing order (a fixed order): f(q, on_side_b).
  template <class F>
  void for_each_of(std::size_t k, F&& f) const {
    for (auto m = std::size_t(first[k]); m < std::size_t(first[k + 1]); ++m) {
      const auto e = std::size_t(incident[m]);
      f(e >> 1, (e & 1) != 0);
    }
  }
  void clear() {
    for (auto* v : {&a, &b, &type})
      v->clear();
    key.clear();
    a_is_low.clear();
    for (auto* v : {&hx, &hy, &hz})
      v->clear();
  }
  void push(index ia, index ib) { a.push_back(ia), b.push_back(ib); }
  void append(const Interactions& o) {
    a.insert(a.end(), o.a.begin(), o.a.end());
    b.insert(b.end(), o.b.begin(), o.b.end());
  }
  // Indexes the entries per particle (b_is_particle: b is a particle index, not a plane's) and
  // starts every history at zero.
  void finish(std::size_t n_particles, bool b_is_particle) {
    if (2 * size() + 1 > std::size_t(std::numeric_limits<index>::max()))
      throw std::length_error(fmt::format("{} interactions: more than 32-bit list indices hold "
                                          "(at most {})",
                                          size(), std::numeric_limits<index>::max() / 2));
    first.assign(n_particles + 1, 0);
    for (std::size_t q = 0; q < size(); ++q) {
      ++first[static_cast<std::size_t>(a[q]) + 1];
      if (b_is_particle) ++first[static_cast<std::size_t>(b[q]) + 1];
    }
    for (std::size_t p = 0; p < n_particles; ++p)
      first[p + 1] += first[p];
    incident.resize(static_cast<std::size_t>(first[n_particles]));
    std::vector<index> fill(first.begin(), first.end() - 1);
    for (std::size_t q = 0; q < size(); ++q) {
      incident[static_cast<std::size_t>(fill[static_cast<std::size_t>(a[q])]++)] = index(2 * q);
      if (b_is_particle)
        incident[static_cast<std::size_t>(fill[static_cast<std::size_t>(b[q])]++)] =
            index(2 * q + 1);
    }
    hx.assign(size(), T(0)), hy.assign(size(), T(0)), hz.assign(size(), T(0));
    changed();
  }

  // Copies history from an earlier list to the same keys here; keys absent here are dropped.
  // A pair whose two sides swapped roles (a re-ordering) gets its history reversed. The old
  // entries with a live history are bucketed by the low id of their key (a counting sort), so
  // each new entry scans only the few entries of its own low id: linear in the list sizes.
  void carry_history_from(const Interactions& old) {
    const auto live_at = [&](std::size_t k) {
      return old.hx[k] != 0 || old.hy[k] != 0 || old.hz[k] != 0;
    };
    std::size_t buckets = 0;
    for (std::size_t k = 0; k < old.size(); ++k)
      if (live_at(k)) buckets = std::max<std::size_t>(buckets, (old.key[k] >> 32) + 2);
    std::vector<std::size_t> start(buckets + 1, 0), live;
    for (std::size_t k = 0; k < old.size(); ++k)
      if (live_at(k)) ++start[(old.key[k] >> 32) + 1];
    for (std::size_t b = 0; b < buckets; ++b)
      start[b + 1] += start[b];
    live.resize(start[buckets]);
    std::vector<std::size_t> fill(start.begin(), start.end() - 1);
    for (std::size_t k = 0; k < old.size(); ++k)
      if (live_at(k)) live[fill[old.key[k] >> 32]++] = k;
#pragma omp parallel for schedule(static)
    for (std::size_t k = 0; k < size(); ++k) {
      const std::size_t lo = key[k] >> 32;
      if (lo + 1 >= buckets) continue;
      for (std::size_t e = start[lo]; e < start[lo + 1]; ++e) {
        const std::size_t o = live[e];
        if (old.key[o] != key[k]) continue;
        const T s = old.a_is_low[o] == a_is_low[k] ? T(1) : T(-1);
        hx[k] = s * old.hx[o], hy[k] = s * old.hy[o], hz[k] = s * old.hz[o];
        break;
      }
    }
  }
};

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
    cells_.setup(box, cell_range(r_max, gap_range_, skin_));
    p.permute(cells_.sort(p));

    // The lists of the last build stay as the spare lists: their storage is reused, not freed
    // and allocated afresh (which cost page faults and zeroing at every rebuild: perf, ~15%).
    std::swap(pairs, previous_pairs_), std::swap(planes, previous_planes_);
    build_pairs(p, box);
    build_planes(p, walls);
    pairs.carry_history_from(previous_pairs_);
    planes.carry_history_from(previous_planes_);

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
          for (auto [i, j] : entries)
            mine.push(i, j);
      }
    }
    pairs.clear();
    for (auto& t : part)
      pairs.append(t);
    pairs.finish(p.size(), true);
    label(pairs, p, [&](std::size_t j) { return std::pair{p.id[j], p.material[j]}; });
  }

  // Each entry's key, orientation and material-pair type; partner(b) gives side b's id code
  // (a plane's is -(k+1), as in pair_key) and material.
  template <class Partner>
  void label(Interactions<T>& list, const Particles<T>& p, Partner partner) const {
    list.key.resize(list.size());
    list.type.resize(list.size());
    list.a_is_low.resize(list.size());
#pragma omp parallel for schedule(static)
    for (std::size_t q = 0; q < list.size(); ++q) {
      const auto i = static_cast<std::size_t>(list.a[q]);
      const auto [b_id, b_material] = partner(static_cast<std::size_t>(list.b[q]));
      list.key[q] = pair_key(p.id[i], b_id);
      list.a_is_low[q] = b_id < 0 || p.id[i] < b_id;
      list.type[q] = p.material[i] * n_materials_ + b_material;
    }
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
      for (auto [k, w] : entries)
        planes.push(k, w);
    planes.finish(p.size(), false);
    label(planes, p, [&](std::size_t w) {
      return std::pair{-static_cast<std::int64_t>(w) - 1, index(walls[w].material)};
    });
  }

  CellList<T> cells_;
  T gap_range_ = 0, skin_ = 0;
  int n_materials_ = 1;
  std::int64_t rebuilds_ = 0;
  std::vector<T> x0_, y0_, z0_;
  Interactions<T> previous_pairs_, previous_planes_; // spare storage (rebuild)
  std::vector<Interactions<T>> thread_parts_;        // per-thread entries of build_pairs
};

} // namespace dem
