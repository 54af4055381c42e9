#pragma once
// How a parallel pass divides its items among the threads: contiguous ranges (a static schedule,
// so each thread keeps its particles' cache lines from pass to pass), whose widths follow the
// threads' measured speeds. Two cores are not always equally fast: on a shared VM one vCPU's
// last-level cache can be loaded by another tenant, and hybrid CPUs have slower cores. On this
// project's VM one vCPU ran the drift and the force sum 1.5-1.9x slower than the other within the
// same step (BENCHMARKS.md, session 12), and an equal split waits for the slow one. A dynamic
// schedule adapts as well, but measured 1.5-2.2x slower than the static one here (2-thread dry
// step: static 0.29 ms, guided 0.43, dynamic,256 0.50, dynamic,64 0.64): its chunks land on
// either vCPU, so their cache lines move, and each chunk takes a shared counter, whose line
// takes ~0.5 us from one vCPU to the other. The engine's explicit step uses it (drift, pair
// stage, force sum); the backward-Euler solve keeps equal ranges. Results do not depend on the
// split: every item's arithmetic is its own, and the sums that read them run in a fixed order.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <fmt/format.h>
#include <omp.h>
#include <span>
#include <stdexcept>
#include <utility>
#include <vector>

namespace dem {

class ThreadShares {
public:
  // The items [first, last) of n that thread t of `threads` takes (inside a parallel region, or
  // on_threads' plain call: read-only). Equal ranges while the shares are not for `threads`
  // threads.
  std::pair<std::size_t, std::size_t> range(std::size_t n, int t, int threads) const {
    const auto at = [&](int k) {
      if (!for_count(threads)) return n * std::size_t(k) / std::size_t(threads);
      return std::min(n, std::size_t(bound_[std::size_t(k)] * double(n) + 0.5));
    };
    return {at(t), t + 1 == threads ? n : at(t + 1)};
  }

  // Thread t of `threads` took `seconds` for `items` items of the pass (done() records a thread's
  // own range; a test can feed times of its own). Each thread writes only its own slot, a cache
  // line of its own.
  void record(int t, int threads, std::size_t items, double seconds) {
    if (!for_count(threads)) return;
    auto& b = busy_[std::size_t(t)];
    b.items += double(items), b.seconds += seconds;
  }

  // This thread's range of n items inside a parallel region (or on_threads' plain call: all n),
  // with the time it started on them:
  // the pass runs over [first, last), then done(mine) records how long it took.
  struct Mine {
    std::size_t first, last;
    int thread, threads;
    double start;
  };
  Mine mine(std::size_t n) const {
    const int t = omp_get_thread_num(), threads = omp_get_num_threads();
    const auto [first, last] = range(n, t, threads);
    return {first, last, t, threads, omp_get_wtime()};
  }
  void done(const Mine& m) {
    record(m.thread, m.threads, m.last - m.first, omp_get_wtime() - m.start);
  }

  // Between passes (outside any parallel region): each thread's speed (items / seconds since the
  // last call) gives its target share, and each width moves halfway to it, so one noisy
  // measurement does not swing the split; then the times start afresh. With w the widths and
  // t the targets, w <- (w + t) / (1 + sum t): the fixed point is w = t / sum t. `threads` is the
  // count the next passes run with: a different count starts from equal shares (fixed shares for
  // another count are refused).
  void rebalance(int threads) {
    const auto T = std::size_t(threads);
    if (!for_count(threads)) {
      if (fixed_)
        throw std::logic_error(fmt::format("ThreadShares: fixed shares for {} threads, the pass "
                                           "runs {}",
                                           bound_.size() - 1, T));
      bound_.resize(T + 1);
      for (std::size_t k = 0; k <= T; ++k)
        bound_[k] = double(k) / double(T);
      busy_.assign(T, {});
      return;
    }
    const auto timed = [](const Busy& b) { return b.seconds > 0; };
    if (!fixed_ && T > 1 && std::all_of(busy_.begin(), busy_.end(), timed)) {
      double total_speed = 0;
      for (const auto& b : busy_)
        total_speed += b.items / b.seconds;
      // Before the renormalising, at least a twentieth of an equal share: a thread's speed stays
      // measurable.
      const auto target = [&](std::size_t k) {
        return std::max(busy_[k].items / busy_[k].seconds / total_speed, min_share / double(T));
      };
      double at = 0, old_lower = 0;
      for (std::size_t k = 0; k < T; ++k) {
        const double width = bound_[k + 1] - old_lower;
        old_lower = bound_[k + 1];
        bound_[k] = at;
        at += 0.5 * (width + target(k));
      }
      for (std::size_t k = 1; k < T; ++k)
        bound_[k] /= at; // the shares add up to 1 again
      bound_[T] = 1;
    }
    for (auto& b : busy_)
      b = {};
  }

  // Fixed shares (widths, one per thread, > 0, normalised here), which rebalance() keeps: to
  // check that results do not depend on the split.
  void fix(std::span<const double> widths) {
    double total = 0;
    for (double w : widths) {
      if (!(w > 0) || !std::isfinite(w))
        throw std::invalid_argument(
            fmt::format("ThreadShares::fix: width {}; allowed: finite > 0", w));
      total += w;
    }
    bound_.assign(1, 0.0);
    for (double w : widths)
      bound_.push_back(bound_.back() + w / total);
    bound_.back() = 1;
    busy_.assign(widths.size(), {});
    fixed_ = true;
  }
  // Cumulative shares: thread t takes [bounds()[t], bounds()[t+1]) of the items.
  std::span<const double> bounds() const { return bound_; }
  // The items thread t recorded since the last rebalance(): what the passes since gave it (t
  // below the thread count of the last rebalance() or fix()).
  double recorded_items(int t) const { return busy_.at(std::size_t(t)).items; }

  static constexpr double min_share = 0.05;

private:
  // Whether the shares are for a team of `threads`.
  bool for_count(int threads) const { return std::size_t(threads) + 1 == bound_.size(); }

  struct alignas(64) Busy {
    double items = 0, seconds = 0;
  };
  bool fixed_ = false;
  std::vector<double> bound_;
  std::vector<Busy> busy_;
};

} // namespace dem
