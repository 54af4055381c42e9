#pragma once
// The tangential history a list rebuild carries from the old entries to the new ones, by the stable
// ids of each pair's particles.
#include "core/interactions.hpp"
#include <algorithm>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

namespace dem {

// The key of entry q of `list` (pair_key of its ids) and whether id(a) < id(b), from the
// particles' ids; b_is_particle: b is a particle (else plane k, id code -(k+1)).
template <std::floating_point T>
inline std::pair<std::uint64_t, bool> pair_orientation(const Interactions<T>& list,
                                                       std::span<const std::int64_t> id,
                                                       std::size_t q, bool b_is_particle) {
  const std::int64_t ia = id[std::size_t(list.a[q])],
                     ib = b_is_particle ? id[std::size_t(list.b[q])] : -std::int64_t(list.b[q]) - 1;
  return {pair_key(ia, ib), ib < 0 || ia < ib};
}

// What a rebuild carries from the old list to the new: the entries with a history (not zero),
// keyed by stable ids and bucketed by the low id of the key (a counting sort), so each new entry
// scans only the few entries of its own low id (linear in the list sizes). Taken before the
// particles are re-ordered (the keys come from the ids in the old slots): the new list is then
// built in the old list's storage, and no second list is held (lubricated: ~50 B per listed pair).
template <std::floating_point T>
class CarriedHistory {
public:
  void take(const Interactions<T>& list, std::span<const std::int64_t> id, bool b_is_particle) {
    // Two passes over the live entries, the key computed in each: a stored key (8 B more per live
    // entry) raised the dry peak RSS at 1e6 by 8%.
    live_.clear();
    start_.clear();
    for (std::size_t q = 0; q < list.size(); ++q)
      if (list.hx[q] != 0 || list.hy[q] != 0 || list.hz[q] != 0) {
        const std::size_t bucket = pair_orientation(list, id, q, b_is_particle).first >> 32;
        if (start_.size() < bucket + 2) start_.resize(bucket + 2, 0);
        ++start_[bucket + 1];
        live_.push_back(index(q));
      }
    for (std::size_t b = 0; b + 1 < start_.size(); ++b)
      start_[b + 1] += start_[b];
    const std::size_t n = live_.size();
    key_.resize(n), a_is_low_.resize(n), hx_.resize(n), hy_.resize(n), hz_.resize(n);
    std::vector<std::size_t> fill(start_.begin(), start_.empty() ? start_.end() : start_.end() - 1);
    for (const auto q : live_) {
      const auto [key, low] = pair_orientation(list, id, std::size_t(q), b_is_particle);
      const std::size_t at = fill[key >> 32]++;
      key_[at] = key, a_is_low_[at] = low;
      hx_[at] = list.hx[q], hy_[at] = list.hy[q], hz_[at] = list.hz[q];
    }
  }
  // Gives each entry of `list` (its histories zero) the history taken for its pair, reversed
  // where its two sides swapped roles (a re-ordering).
  void give(Interactions<T>& list, std::span<const std::int64_t> id, bool b_is_particle) const {
    const std::size_t buckets = start_.empty() ? 0 : start_.size() - 1; // low ids 0..buckets-1
#pragma omp parallel for schedule(static)
    for (std::size_t q = 0; q < list.size(); ++q) {
      const auto [key, low] = pair_orientation(list, id, q, b_is_particle);
      const std::size_t lo = key >> 32;
      if (lo >= buckets) continue;
      for (std::size_t e = start_[lo]; e < start_[lo + 1]; ++e) {
        if (key_[e] != key) continue;
        const T s = a_is_low_[e] == low ? T(1) : T(-1);
        list.hx[q] = s * hx_[e], list.hy[q] = s * hy_[e], list.hz[q] = s * hz_[e];
        break;
      }
    }
  }

private:
  using index = typename Interactions<T>::index;
  std::vector<index> live_;        // take's entries with a history, in list order
  std::vector<std::size_t> start_; // bucket b (low id b): entries [start_[b], start_[b + 1])
  std::vector<std::uint64_t> key_;
  std::vector<std::uint8_t> a_is_low_;
  std::vector<T> hx_, hy_, hz_;
};

} // namespace dem
