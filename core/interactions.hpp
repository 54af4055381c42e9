#pragma once
// The entries of a pair list (particle pairs or particle-plane pairs) with their per-pair history,
// indexed per particle for the per-particle sum, and the stable key of a pair of ids.
#include "core/overwrite.hpp"
#include "core/simd.hpp"
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <fmt/format.h>
#include <limits>
#include <omp.h>
#include <stdexcept>
#include <utility>
#include <vector>

namespace dem {

// Stable key of a pair of ids, independent of storage order; planes use the code -(k+1).
inline std::uint64_t pair_key(std::int64_t a, std::int64_t b) {
  if (b >= 0 && b < a) std::swap(a, b);
  return (static_cast<std::uint64_t>(a) << 32) | static_cast<std::uint32_t>(b);
}

// Entries (particle pairs or particle-plane pairs) with history (but for the far lists); a or b
// index the partner.
// NeighborList builds them in chunks of consecutive cells; each chunk holds its entries in contact
// at the rebuild ("near") and then the rest ("far"), both sorted by a. Contacts last many steps,
// so most blocks of a far part hold no contact, and the pair stage skips the model for a block
// with no entry in its range; a particle's entries stay within its chunk, close in memory.
template <std::floating_point T>
struct Interactions {
  using index = simd::list_index;
  std::vector<index> a, b; // storage index of i, and of j (or the plane index)
  // Material-pair index, mat_a * n_materials + mat_b; empty with one material (the pair stage
  // then reads none).
  std::vector<index> type;
  // History, zero for an entry not in contact, oriented from a to b: a re-ordering that swaps
  // the sides negates it (CarriedHistory). Empty for a list whose entries never touch (a far
  // list): the pair stage then neither loads nor stores one.
  std::vector<T> hx, hy, hz;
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
    f(a), f(b), f(type), f(hx), f(hy), f(hz), f(first), f(incident);
  }
  // Visits the entries of particle k in increasing order (a fixed order): f(q, on_side_b).
  template <class F>
  void for_each_of(std::size_t k, F&& f) const {
    for (auto m = std::size_t(first[k]); m < std::size_t(first[k + 1]); ++m) {
      const auto e = std::size_t(incident[m]);
      f(e >> 1, (e & 1) != 0);
    }
  }
  // finish's per-thread scratch, kept by the caller between calls so that a prune allocates
  // nothing (not state: no checkpoint holds it): per thread, its entries of each particle, then
  // where the next of them goes in incident (threads x particles x 4 B: at 1e6 particles 4 MB
  // per thread), and the entries of the threads' particle ranges before each.
  struct IndexScratch {
    std::vector<std::vector<index>> next_slot;
    std::vector<std::size_t> entries_before;
  };
  // Indexes the entries per particle (b_is_particle: b is a particle index, not a plane's) and
  // starts every history at zero (with_history; else the list holds none). A counting sort on all
  // threads (a pruned list is indexed at every prune, and the serial sort had the second thread
  // wait: BENCHMARKS.md session 15): thread t counts its range of entries per particle, and its
  // entries of particle k go after those of threads t' < t, so each particle's entries stay in
  // increasing order, the same for any thread count.
  void finish(std::size_t n_particles, bool b_is_particle, IndexScratch& scratch,
              bool with_history = true) {
    if (2 * size() + 1 > std::size_t(std::numeric_limits<index>::max()))
      throw std::length_error(fmt::format("{} interactions: more than 32-bit list indices hold "
                                          "(at most {})",
                                          size(), std::numeric_limits<index>::max() / 2));
    const std::size_t m = size(), n = n_particles;
    resize_for_overwrite(first, n + 1);
    resize_for_overwrite(incident, b_is_particle ? 2 * m : m);
    for (auto* h : {&hx, &hy, &hz})
      resize_for_overwrite(*h, with_history ? m : 0);
    // A plane list without planes: no counts to make (the sort would clear and scan every
    // particle's counts on every thread, at every rebuild).
    if (m == 0) {
      std::fill(first.begin(), first.end(), index(0));
      changed();
      return;
    }
    const auto threads = std::size_t(omp_get_max_threads());
    auto& next_slot = scratch.next_slot;
    auto& entries_before = scratch.entries_before;
    next_slot.resize(threads);
    entries_before.assign(threads + 1, 0);
#pragma omp parallel num_threads(int(threads))
    {
      const auto t = std::size_t(omp_get_thread_num()), nt = std::size_t(omp_get_num_threads());
      const std::size_t q0 = m * t / nt, q1 = m * (t + 1) / nt, k0 = n * t / nt,
                        k1 = n * (t + 1) / nt;
      auto& mine = next_slot[t];
      mine.assign(n, 0);
      for (std::size_t q = q0; q < q1; ++q) {
        ++mine[std::size_t(a[q])];
        if (b_is_particle) ++mine[std::size_t(b[q])];
      }
#pragma omp barrier
      // Offsets within this range of particles: particle by particle, thread by thread.
      std::size_t run = 0;
      for (std::size_t k = k0; k < k1; ++k) {
        for (std::size_t u = 0; u < nt; ++u) {
          const std::size_t c = next_slot[u][k];
          next_slot[u][k] = index(run), run += c;
        }
        first[k + 1] = index(run);
      }
      entries_before[t + 1] = run;
#pragma omp barrier
#pragma omp single
      {
        first[0] = 0;
        for (std::size_t u = 0; u < nt; ++u)
          entries_before[u + 1] += entries_before[u];
      }
      const std::size_t base = entries_before[t];
      for (std::size_t k = k0; k < k1; ++k) {
        first[k + 1] = index(first[k + 1] + base);
        for (std::size_t u = 0; u < nt; ++u)
          next_slot[u][k] = index(next_slot[u][k] + base);
      }
#pragma omp barrier
      for (std::size_t q = q0; q < q1; ++q) {
        incident[std::size_t(mine[std::size_t(a[q])]++)] = index(2 * q);
        if (b_is_particle) incident[std::size_t(mine[std::size_t(b[q])]++)] = index(2 * q + 1);
        if (with_history) hx[q] = hy[q] = hz[q] = T(0);
      }
    }
    changed();
  }
};

} // namespace dem
