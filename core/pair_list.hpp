#pragma once
// Verlet pair list (i < j in storage order) with a skin, and the particle-plane list beside it:
// when to rebuild them and how (sort by cell, search, carry the history over). Each entry carries
// a 3-component history (the tangential spring; the far lists below hold none); a rebuild
// carries it to the same pair of stable ids (CarriedHistory), so it survives every re-ordering
// of the particles.
//
// Pruning (a dual list, as GROMACS's dynamic pruning): with a prune margin between 0 and the skin,
// the rebuild lists every pair within range + skin as a candidate, and `pairs` holds only the
// candidates within range + margin, selected again whenever two particles may have moved the
// margin relative to each other since (prune). Each step then screens and sums the pruned list: in
// a dense dry layer a skin's list holds ~2.5x the pairs in contact, and each listed pair out of
// range costs the pair stage its screen and the per-particle sum a record (BENCHMARKS.md, session
// 13). Forces do not change: a candidate left out stays beyond the range until the next prune, and
// the pruned list keeps the candidates' order, so every particle's sum adds the same non-zero terms
// in the same order (bit for bit, tested; every pass over the list takes its entries past the last
// full block as one padded SIMD batch, so the list's end, which moves at every prune, changes no
// entry's arithmetic).
//
// A far field (multiple time stepping: slow forces evaluated less often, Engine::far_field): with
// far gaps g_0 < g_1 < ... at or above the range of every force with history (0 for Hertz-Mindlin)
// and below the model's range, each prune also splits the selection into shells: `pairs` takes the
// candidates within g_0 + margin, `far_pairs[s]` those beyond g_s + margin and within
// g_(s+1) + margin (the last: within range + margin). Until the next prune a pair of shell s stays
// at a gap above g_s (the margin is the prune's guarantee), so it is never in contact and holds no
// history: the engine evaluates each shell less often, the farther the less (Engine::far_field).
#include "core/carried_history.hpp"
#include "core/cell_list.hpp"
#include "core/pair_search.hpp"
#include "core/plane.hpp"
#include <algorithm>
#include <array>
#include <cstdint>
#include <functional>
#include <initializer_list>
#include <limits>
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
  // With a far field (far gaps and pruning), one list per shell: the candidates beyond its far
  // gap + margin and within the next one's (the last: range + margin), in candidate order; they
  // hold no history arrays (their pairs never touch until the next prune). Else none.
  std::vector<Interactions<T>> far_pairs;
  // At most this many shells (select_pruned screens a block for each in SIMD lanes).
  static constexpr std::size_t max_far_shells = 8;

  // range: the largest surface gap at which any model acts (0 for contact-only models);
  // prune_margin (m): how far past the range the pruned list reaches (pruning only for
  // 0 < prune_margin < skin).
  // A configuration other than the present lists were built with (range, skin, margin, number
  // of materials, far gaps; a restored checkpoint's included), or other planes, makes them stale:
  // the next check rebuilds them (built_for is false); so does another box (upkeep: the cells and
  // the wrapped positions are the box's). far_gaps (m, increasing): where each shell of the far
  // field starts (file comment); none: no far field.
  void configure(T range, T skin, int n_materials, T prune_margin = 0,
                 std::span<const Plane<T>> walls = {}, std::span<const T> far_gaps = {}) {
    if (far_gaps.size() > max_far_shells)
      throw std::invalid_argument(
          fmt::format("{} far shells: at most {}", far_gaps.size(), max_far_shells));
    // select_pruned's shells are nested (Picks::list_of): each gap beyond the one before.
    if (std::adjacent_find(far_gaps.begin(), far_gaps.end(), std::greater_equal<T>()) !=
        far_gaps.end())
      throw std::invalid_argument("NeighborList::configure: the far gaps must increase");
    gap_range_ = range, skin_ = skin, n_materials_ = n_materials, prune_margin_ = prune_margin;
    far_gaps_.assign(far_gaps.begin(), far_gaps.end());
    if (built_with_ != configuration() || built_walls_ != flattened(walls)) x0_.clear();
  }
  // Every array, for checkpoints (a restore sizes far_pairs first).
  template <class F>
  void for_each_array(F&& f) {
    pairs.for_each_array(f), planes.for_each_array(f);
    for (auto& far : far_pairs)
      far.for_each_array(f);
    f(x0_), f(y0_), f(z0_);
    f(candidates_.a), f(candidates_.b), f(candidate_of_), f(x_pruned_), f(y_pruned_), f(z_pruned_);
    f(built_with_), f(shift_), f(built_walls_), f(built_box_);
  }
  T skin() const { return skin_; }
  T gap_range() const { return gap_range_; }
  bool pruning() const { return prune_margin_ > 0 && prune_margin_ < skin_; }
  // Whether the pruned selection splits off far lists (file comment).
  bool far_field() const {
    return pruning() && !far_gaps_.empty() && far_gaps_.front() >= 0 &&
           far_gaps_.back() < gap_range_;
  }
  std::int64_t rebuild_count() const { return rebuilds_; }
  std::int64_t prune_count() const { return prunes_; }
  // The pairs listed at the last rebuild (with pruning; else `pairs` itself).
  std::size_t candidate_count() const { return pruned_build() ? candidates_.size() : pairs.size(); }
  const CellList<T>& cells() const { return cells_; }

  // Cell width: the longest centre distance a listed pair can have.
  static T cell_range(T r_max, T gap_range, T skin) { return 2 * r_max + gap_range + skin; }

  // Displacements of particles [begin, end) since the last rebuild (d) and since the last prune
  // (e; without pruning e = d), each measured from its reference shift c: a pair (i, j) moves
  // apart or together by at most |d_i - d_j| <= |d_i - c| + |d_j - c| for any vector c, so
  // 2 max |d - c| bounds it as well as 2 max |d| does. The shifts are the centres of the
  // displacements' boxes at the previous measurement (upkeep): where the particles drift
  // together, or a wall carries its neighbours along (a sheared cell: the bounds halve, measured
  // in BENCHMARKS.md, session 14), the lists last longer. The plain bounds are kept too (the
  // smaller serves), and the box of d serves the plane list.
  struct Moved {
    T shifted2 = 0, plain2 = 0;                               // max |d - c|^2, max |d|^2 (m^2)
    std::array<T, 3> lo{big, big, big}, hi{-big, -big, -big}; // the box of d (m)
    // Of two ranges of particles: the measurement of both (exact, in any order).
    void merge(const Moved& o) {
      shifted2 = std::max(shifted2, o.shifted2), plain2 = std::max(plain2, o.plain2);
      for (std::size_t a = 0; a < 3; ++a)
        lo[a] = std::min(lo[a], o.lo[a]), hi[a] = std::max(hi[a], o.hi[a]);
    }
    bool any() const { return lo[0] <= hi[0]; } // else no particles were measured
    T bound2() const { return std::min(shifted2, plain2); }
    T centre(std::size_t a) const { return any() ? (lo[a] + hi[a]) / 2 : T(0); }
    static constexpr T big = std::numeric_limits<T>::max();
  };
  struct Displacements {
    Moved since_rebuild, since_prune;
    void merge(const Displacements& o) {
      since_rebuild.merge(o.since_rebuild), since_prune.merge(o.since_prune);
    }
  };
  Displacements displacements(const Particles<T>& p, std::size_t begin, std::size_t end) const {
    if (!built_for(p)) return {};
    Displacements m;
    m.since_rebuild = measure(p, x0_, y0_, z0_, shift_.data(), begin, end);
    // Without pruning both references are the rebuild's: measured once.
    m.since_prune = pruned_build()
                        ? measure(p, x_pruned_, y_pruned_, z_pruned_, shift_.data() + 3, begin, end)
                        : m.since_rebuild;
    return m;
  }
  // Whether the lists were built for these particles (a restored list: with whole arrays); the
  // box they were built in is upkeep's check (built_in).
  bool built_for(const Particles<T>& p) const {
    return x0_.size() == p.size() && shift_.size() == 6 && built_walls_.size() % 7 == 0;
  }

  // What the lists need after the move measured by displacements() over all particles: a
  // rebuild once a pair may have come within range + skin unseen (2 |d - c_d| and 2 |d| above
  // the skin), or a sphere within range of a plane (a displacement in the box of d moving a skin
  // toward the plane: a plane does not move, and the box's corner bounds d . n), or a particle
  // half a period past where the rebuild wrapped it (a common drift along a periodic axis uses up
  // no skin: coordinates would otherwise grow without bound and, in float, lose the steps'
  // moves to rounding); else a prune once a candidate left out may have come within range
  // (2 |e - c_e| and 2 |e| above the margin). The boxes' centres become the next measurement's
  // shifts (a rebuild or a prune zeroes its own).
  enum class Upkeep { none, prune, rebuild };
  Upkeep upkeep(const Particles<T>& p, const Box<T>& box, const Displacements& m) {
    const Moved& d = m.since_rebuild;
    if (!built_for(p) || !built_in(box) || d.bound2() > skin_ * skin_ / 4) return Upkeep::rebuild;
    for (std::size_t w = 0; d.any() && w < built_walls_.size(); w += 7) {
      const T* normal = built_walls_.data() + w + 3;
      T toward = 0; // the largest -d . n over the box of d
      for (std::size_t a = 0; a < 3; ++a)
        toward += std::max(-normal[a] * d.lo[a], -normal[a] * d.hi[a]);
      if (toward > skin_) return Upkeep::rebuild;
    }
    for (std::size_t a = 0; d.any() && a < 3; ++a)
      if (box.periodic[a] && std::max(-d.lo[a], d.hi[a]) > box.length(int(a)) / 2)
        return Upkeep::rebuild;
    for (std::size_t a = 0; a < 3; ++a)
      shift_[a] = d.centre(a), shift_[3 + a] = m.since_prune.centre(a);
    if (!pruned_build() || m.since_prune.bound2() <= prune_margin_ * prune_margin_ / 4)
      return Upkeep::none;
    return Upkeep::prune;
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
    if (pruning()) {
      build_pairs(p, box, candidates_);
      if (candidates_.size() > std::size_t(std::numeric_limits<ListIndex>::max()))
        throw std::length_error(fmt::format("{} candidate pairs: more than 32-bit list indices "
                                            "hold (at most {})",
                                            candidates_.size(),
                                            std::numeric_limits<ListIndex>::max()));
      select_pruned(p, box, false);
    } else {
      // No pruning: no candidates or prune positions (pruned_build() is false), no far lists.
      candidates_ = {}, candidate_of_ = {}, x_pruned_ = {}, y_pruned_ = {}, z_pruned_ = {};
      far_pairs.clear();
      build_pairs(p, box, pairs);
    }
    finish_pairs(p);
    build_planes(p, walls);
    pair_history_.give(pairs, p.id, true), plane_history_.give(planes, p.id, false);

    x0_ = p.x, y0_ = p.y, z0_ = p.z;
    if (pruning()) x_pruned_ = p.x, y_pruned_ = p.y, z_pruned_ = p.z;
    built_with_ = configuration();
    built_walls_ = flattened(walls);
    const auto b = flattened(box);
    built_box_.assign(b.begin(), b.end());
    shift_.assign(6, T(0));
    ++rebuilds_;
  }

  // Selects `pairs` again from the candidates at the particles' present positions (no
  // re-ordering): each selected candidate keeps the history it had in the old pruned list (both
  // lists are in candidate order, so one merge per thread's range of candidates finds it); a
  // candidate newly selected was beyond the range since the last prune, so its history is zero.
  // Every part runs on all threads (the serial history merge and indexing had the second thread
  // of a sheared cell wait: BENCHMARKS.md session 15).
  void prune(const Particles<T>& p, const Box<T>& box) {
    if (!pruned_build()) throw std::logic_error("NeighborList::prune: the list is not pruned");
    select_pruned(p, box, true);
    finish_pairs(p);
    const std::size_t parts = thread_selected_.size();
#pragma omp parallel for schedule(static)
    for (std::size_t t = 0; t < parts; ++t) {
      const auto& live = thread_live_[t];
      std::size_t i = 0;
      for (std::size_t q = selected_from_[t]; q < selected_from_[t + 1] && i < live.size(); ++q) {
        while (i < live.size() && live[i].candidate < candidate_of_[q])
          ++i;
        if (i < live.size() && live[i].candidate == candidate_of_[q])
          pairs.hx[q] = live[i].h[0], pairs.hy[q] = live[i].h[1], pairs.hz[q] = live[i].h[2];
      }
    }
    x_pruned_ = p.x, y_pruned_ = p.y, z_pruned_ = p.z;
    std::fill(shift_.begin() + 3, shift_.end(), T(0));
    ++prunes_;
  }

private:
  static std::array<T, 9> flattened(const Box<T>& box) {
    std::array<T, 9> v;
    for (std::size_t a = 0; a < 3; ++a)
      v[a] = box.lower[a], v[3 + a] = box.upper[a], v[6 + a] = T(box.periodic[a]);
    return v;
  }
  static std::vector<T> flattened(std::span<const Plane<T>> walls) {
    std::vector<T> v;
    for (const auto& w : walls)
      v.insert(v.end(), w.point.begin(), w.point.end()),
          v.insert(v.end(), w.normal.begin(), w.normal.end()), v.push_back(T(w.material));
    return v;
  }

  // The displacements of particles [begin, end) from the reference positions (ref_x, ref_y,
  // ref_z), and from them shifted by c (3 values). One pass over restrict pointers, which GCC
  // vectorises.
  static Moved measure(const Particles<T>& p, const std::vector<T>& ref_x,
                       const std::vector<T>& ref_y, const std::vector<T>& ref_z, const T* c,
                       std::size_t begin, std::size_t end) {
    const T* __restrict x = p.x.data(), * __restrict y = p.y.data(), * __restrict z = p.z.data();
    const T* __restrict rx = ref_x.data(), * __restrict ry = ref_y.data(), * __restrict rz = ref_z.data();
    const T cx = c[0], cy = c[1], cz = c[2];
    Moved m;
    T s2 = m.shifted2, d2 = m.plain2, lx = m.lo[0], ly = m.lo[1], lz = m.lo[2], hx = m.hi[0],
      hy = m.hi[1], hz = m.hi[2];
#pragma omp simd reduction(max : s2, d2, hx, hy, hz) reduction(min : lx, ly, lz)
    for (std::size_t k = begin; k < end; ++k) {
      const T dx = x[k] - rx[k], dy = y[k] - ry[k], dz = z[k] - rz[k];
      const T sx = dx - cx, sy = dy - cy, sz = dz - cz;
      d2 = std::max(d2, dx * dx + dy * dy + dz * dz);
      s2 = std::max(s2, sx * sx + sy * sy + sz * sz);
      lx = std::min(lx, dx), ly = std::min(ly, dy), lz = std::min(lz, dz);
      hx = std::max(hx, dx), hy = std::max(hy, dy), hz = std::max(hz, dz);
    }
    m.shifted2 = s2, m.plain2 = d2, m.lo = {lx, ly, lz}, m.hi = {hx, hy, hz};
    return m;
  }

  // Whether the lists were built in this box (no allocation: this runs every step).
  bool built_in(const Box<T>& box) const {
    const auto b = flattened(box);
    return built_box_.size() == b.size() && std::equal(b.begin(), b.end(), built_box_.begin());
  }

  // `count` per-thread parts of a parallel pass (one or more per thread asked for), all cleared (a
  // team may come with fewer threads than asked: the parts of the missing ones stay empty).
  template <class Part>
  static void fresh_parts(std::vector<Part>& parts, int count) {
    parts.resize(static_cast<std::size_t>(count));
    for (auto& t : parts)
      t.clear();
  }
  // Where each part starts when the parts are written one after the other, in thread order (the
  // same list for any thread count): from[u] = the sizes of the parts before u; from.back() = all.
  template <class Part>
  static void part_offsets(const std::vector<Part>& parts, std::vector<std::size_t>& from) {
    from.assign(parts.size() + 1, 0);
    for (std::size_t u = 0; u < parts.size(); ++u)
      from[u + 1] = from[u] + parts[u].size();
  }
  // Inside a parallel region, on every thread: once for all, the parts' offsets into `from`
  // (shared) and sized(total); then put(q, element) for this thread's parts `mine`, each element
  // at its slot q. Each thread writes its own (a serial copy had the other thread wait: perf of
  // the 2-thread rebuild, BENCHMARKS.md session 15).
  template <class Part, class Sized, class Put>
  static void write_parts(const std::vector<Part>& parts, std::initializer_list<std::size_t> mine,
                          std::vector<std::size_t>& from, Sized&& sized, Put&& put) {
#pragma omp single
    {
      part_offsets(parts, from);
      sized(from.back());
    }
    for (const std::size_t u : mine)
      for (std::size_t k = 0, q = from[u]; k < parts[u].size(); ++k, ++q)
        put(q, parts[u][k]);
  }
  // The same for parts of entries (a, b) into `out`, sized in place, not pushed: a list grown by
  // doubling would keep up to twice its size (at 1e6 lubricated, ~0.2 kB per particle).
  template <class Part>
  static void write_parts(const std::vector<Part>& parts, std::initializer_list<std::size_t> mine,
                          std::vector<std::size_t>& from, Interactions<T>& out) {
    write_parts(
        parts, mine, from,
        [&](std::size_t total) {
          resize_for_overwrite(out.a, total), resize_for_overwrite(out.b, total);
        },
        [&](std::size_t q, const auto& entry) { out.a[q] = entry.first, out.b[q] = entry.second; });
  }

  // Whether the present lists were built pruned (the candidates and the prune positions exist).
  bool pruned_build() const { return pruning() && x_pruned_.size() == x0_.size(); }

  // The candidates within range + prune margin at the present positions, in candidate order:
  // their sides into pairs.a, pairs.b and their candidate indices into candidate_of_; with a far
  // field, those beyond a far gap + margin into its shell's far list instead (a, b). Threads take
  // contiguous ranges of candidates and write them in thread order (the same list for any thread
  // count); `carry`: each thread first keeps aside the old pruned list's entries of its range that
  // have a history (in contact: a few per particle), for prune's merge. The test runs in SIMD
  // lanes (the scalar test was ~8% of the sheared cell's run at a margin of a tenth, perf:
  // BENCHMARKS.md session 13); the remainder takes the same arithmetic one candidate at a time.
  void select_pruned(const Particles<T>& p, const Box<T>& box, bool carry) {
    const std::size_t n = candidates_.size();
    const int threads = omp_get_max_threads();
    auto& part = thread_selected_;
    const std::size_t shells = far_field() ? far_gaps_.size() : 0;
    thread_far_.resize(shells), far_from_.resize(shells);
    for (auto& far_part : thread_far_)
      fresh_parts(far_part, threads);
    fresh_parts(part, threads), fresh_parts(thread_live_, threads);
    const T reach_extra = gap_range_ + prune_margin_;
    std::array<T, max_far_shells> shell_extra{};
    for (std::size_t s = 0; s < shells; ++s)
      shell_extra[s] = far_gaps_[s] + prune_margin_;
    far_pairs.resize(shells);
    const NearestImages<T> image(box);
    // Of the separations (dx, dy, dz) at contact distance `contact` (the sum of the radii): the
    // lanes within range + margin, and of those the lanes beyond each far gap + margin (nested,
    // the gaps increasing; none without a far field).
    struct Picks {
      std::uint32_t in;
      std::array<std::uint32_t, max_far_shells> beyond;
      // The list of a lane in range: 0 the near list, s + 1 far shell s.
      std::size_t list_of(int lane) const {
        std::size_t s = 0;
        while (s < beyond.size() && (beyond[s] >> lane & 1u))
          ++s;
        return s;
      }
    };
    const auto within = [&](auto dx, auto dy, auto dz, auto contact) {
      dx = image(dx, 0), dy = image(dy, 1), dz = image(dz, 2);
      const auto d2 = dx * dx + dy * dy + dz * dz;
      Picks picks{simd::lane_bits(within_reach(d2, contact, reach_extra)), {}};
      for (std::size_t s = 0; s < shells; ++s)
        picks.beyond[s] = picks.in & ~simd::lane_bits(within_reach(d2, contact, shell_extra[s]));
      return picks;
    };
    // Where the candidate c of list `list` (Picks::list_of) goes.
    const auto put = [&](std::size_t t, std::size_t list, std::size_t c) {
      (list == 0 ? part[t] : thread_far_[list - 1][t]).push_back(ListIndex(c));
    };
    using B = xsimd::batch<T>;
    constexpr std::size_t W = B::size;
#pragma omp parallel num_threads(threads)
    {
      const auto t = static_cast<std::size_t>(omp_get_thread_num());
      const auto nt = static_cast<std::size_t>(omp_get_num_threads());
      const std::size_t blocks = n / W, first = blocks * t / nt, last = blocks * (t + 1) / nt;
      if (carry) {
        const auto from = [&](std::size_t c) {
          return std::size_t(std::lower_bound(candidate_of_.begin(), candidate_of_.end(), c) -
                             candidate_of_.begin());
        };
        for (std::size_t q = from(first * W), end = t + 1 == nt ? pairs.size() : from(last * W);
             q < end; ++q)
          if (pairs.hx[q] != 0 || pairs.hy[q] != 0 || pairs.hz[q] != 0)
            thread_live_[t].push_back({candidate_of_[q], {pairs.hx[q], pairs.hy[q], pairs.hz[q]}});
      }
      for (std::size_t blk = first; blk < last; ++blk) {
        const std::size_t c = blk * W;
        const auto *ia = candidates_.a.data() + c, *ib = candidates_.b.data() + c;
        const auto at = [](const std::vector<T>& v, const auto* i) {
          return simd::gather_at<B>(v.data(), i);
        };
        const Picks picks = within(at(p.x, ia) - at(p.x, ib), at(p.y, ia) - at(p.y, ib),
                                   at(p.z, ia) - at(p.z, ib), at(p.radius, ia) + at(p.radius, ib));
        for (std::uint32_t in = picks.in; in; in &= in - 1) {
          const int lane = std::countr_zero(in);
          put(t, picks.list_of(lane), c + std::size_t(lane));
        }
      }
      if (t + 1 == nt) {
        for (std::size_t c = blocks * W; c < n; ++c) {
          const auto i = std::size_t(candidates_.a[c]), j = std::size_t(candidates_.b[c]);
          const Picks picks =
              within(p.x[i] - p.x[j], p.y[i] - p.y[j], p.z[i] - p.z[j], p.radius[i] + p.radius[j]);
          if (picks.in) put(t, picks.list_of(0), c);
        }
      }
      // The old list is read (carry) before any thread writes the new one in its storage.
#pragma omp barrier
      write_parts(
          part, {t}, selected_from_,
          [&](std::size_t total) {
            for (auto* v : {&pairs.a, &pairs.b, &candidate_of_})
              resize_for_overwrite(*v, total);
          },
          [&](std::size_t q, ListIndex c) {
            candidate_of_[q] = c, pairs.a[q] = candidates_.a[std::size_t(c)],
            pairs.b[q] = candidates_.b[std::size_t(c)];
          });
      for (std::size_t s = 0; s < shells; ++s) {
        auto& far = far_pairs[s];
        write_parts(
            thread_far_[s], {t}, far_from_[s],
            [&](std::size_t total) {
              resize_for_overwrite(far.a, total), resize_for_overwrite(far.b, total);
            },
            [&](std::size_t q, ListIndex c) {
              far.a[q] = candidates_.a[std::size_t(c)], far.b[q] = candidates_.b[std::size_t(c)];
            });
      }
    }
  }

  // Indexes the pair lists per particle, zero histories, material types.
  void finish_pairs(const Particles<T>& p) {
    const auto finish = [&](Interactions<T>& list, bool with_history) {
      list.finish(p.size(), true, index_scratch_, with_history);
      label(list, p, [&](std::size_t j) { return p.material[j]; });
    };
    finish(pairs, true);
    // A far pair stays beyond its far gap (>= the range of any force with history) until the
    // next prune: it never needs one.
    for (auto& far : far_pairs)
      finish(far, false);
  }

  // Every pair within range + skin into `out` (a, b): the pair list itself, or the candidates.
  void build_pairs(const Particles<T>& p, const Box<T>& box, Interactions<T>& out) {
    const int n_cells = cells_.cell_count();
    const int threads = omp_get_max_threads();
    // Chunks of consecutive cells holding ~128 particles, split among threads by a static
    // schedule: contiguous, ordered chunks per thread, so concatenating the per-thread lists in
    // thread order gives the same list for any thread count.
    const int cells_per_chunk =
        std::max(1, int(128 * std::size_t(n_cells) / std::max<std::size_t>(p.size(), 1)));
    const int n_chunks = (n_cells + cells_per_chunk - 1) / cells_per_chunk;
    auto& part = thread_parts_;
    fresh_parts(part, threads);
    std::vector<std::size_t> part_from;
#pragma omp parallel num_threads(threads)
    {
      // Per thread (a local, not a shared variable): the pushes below store to memory, after which
      // the compiler would reload every array address and 1/L of anything it cannot prove private.
      const PairSearch<T> search(p, box, gap_range_ + skin_);
      auto& mine = part[static_cast<std::size_t>(omp_get_thread_num())];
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
      write_parts(part, {std::size_t(omp_get_thread_num())}, part_from, out);
    }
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

  // The entries touching their plane, then the others, each part in particle order (one chunk,
  // as build_pairs makes per ~128 particles). On all threads (serial, it had the second thread of
  // a rebuild wait: BENCHMARKS.md session 15): threads take contiguous ranges of particles and
  // write their near parts in thread order, then their far parts, the same list for any thread
  // count.
  void build_planes(const Particles<T>& p, std::span<const Plane<T>> walls) {
    const int threads = omp_get_max_threads();
    auto& part = thread_parts_; // each thread's near part, then each thread's far part
    fresh_parts(part, 2 * threads);
    std::vector<std::size_t> part_from;
#pragma omp parallel num_threads(threads)
    {
      const auto t = static_cast<std::size_t>(omp_get_thread_num());
      auto& near = part[t];
      auto& far = part[std::size_t(threads) + t];
#pragma omp for schedule(static)
      for (std::size_t k = 0; k < p.size(); ++k)
        for (std::size_t w = 0; w < walls.size(); ++w) {
          const auto& pl = walls[w];
          const T d = (p.x[k] - pl.point[0]) * pl.normal[0] +
                      (p.y[k] - pl.point[1]) * pl.normal[1] + (p.z[k] - pl.point[2]) * pl.normal[2];
          if (d < p.radius[k] + gap_range_ + skin_)
            (d < p.radius[k] ? near : far).emplace_back(ListIndex(k), ListIndex(w));
        }
      write_parts(part, {t, std::size_t(threads) + t}, part_from, planes);
    }
    planes.finish(p.size(), false, index_scratch_);
    label(planes, p, [&](std::size_t w) { return index(walls[w].material); });
  }

  CellList<T> cells_;
  T gap_range_ = 0, skin_ = 0, prune_margin_ = 0;
  std::vector<T> far_gaps_; // m, increasing: where each far shell starts (none: no far field)
  // What the lists are built for (built_with_): range, skin, prune margin (m), materials, far gaps.
  std::vector<T> configuration() const {
    std::vector<T> c{gap_range_, skin_, prune_margin_, T(n_materials_)};
    c.insert(c.end(), far_gaps_.begin(), far_gaps_.end());
    return c;
  }
  int n_materials_ = 1;
  std::int64_t rebuilds_ = 0, prunes_ = 0;
  std::vector<T> x0_, y0_, z0_; // positions at the last rebuild
  std::vector<T> built_with_;   // the configuration() of the present lists
  // The planes of the last rebuild: point (m), normal and material (the entries' labels), 7 each.
  std::vector<T> built_walls_;
  std::vector<T> built_box_; // the box of the last rebuild: lower, upper (m), periodic (0 or 1)
  std::vector<T> shift_;     // reference shifts c_d, c_e of the displacements (m)
  // Pruning: the candidates (a, b only), each pruned entry's candidate index, the positions at
  // the last prune.
  Interactions<T> candidates_;
  std::vector<typename Interactions<T>::index> candidate_of_;
  std::vector<T> x_pruned_, y_pruned_, z_pruned_;
  // A prune's scratch: per thread, the old list's entries with a history and the count of
  // entries the threads before it selected.
  struct Live {
    typename Interactions<T>::index candidate;
    T h[3];
  };
  std::vector<std::vector<Live>> thread_live_;
  std::vector<std::size_t> selected_from_;
  CarriedHistory<T> pair_history_, plane_history_; // storage of rebuild's carry-over
  // Per-thread entries of build_pairs and build_planes, in the list's 32-bit indices (the
  // search's are 64-bit in double: 8 B more per listed pair held between rebuilds).
  using ListIndex = typename Interactions<T>::index;
  std::vector<std::vector<std::pair<ListIndex, ListIndex>>> thread_parts_;
  typename Interactions<T>::IndexScratch index_scratch_; // both lists' finish
  std::vector<std::vector<ListIndex>> thread_selected_;  // per thread, select_pruned's picks
  // Per far shell, per thread, its picks of the shell, and where each thread's start.
  std::vector<std::vector<std::vector<ListIndex>>> thread_far_;
  std::vector<std::vector<std::size_t>> far_from_;
};

} // namespace dem
