#pragma once
// How a parallel pass divides its items among the threads: contiguous ranges (a static schedule,
// so each thread keeps its particles' cache lines from pass to pass), whose widths follow the
// threads' measured speeds. Two cores are not always equally fast: on a shared VM one vCPU's
// last-level cache can be loaded by another tenant, and hybrid CPUs have slower cores. On this
// project's VM the drift and the force sum ran 1.7x slower on one vCPU than on the other within
// the same step (BENCHMARKS.md, session 12), and an equal split waits for the slow one. A dynamic
// schedule adapts as well but pays a shared counter per chunk (here a cache line takes ~0.5 us
// from one vCPU to the other: 2-thread step 0.29 -> 0.64 ms). Results do not depend on the split:
// every item's arithmetic is its own, and the sums that read them run in a fixed order.
#include <algorithm>
#include <cstddef>
#include <omp.h>
#include <span>
#include <utility>
#include <vector>

namespace dem {

class ThreadShares {
public:
  // The items [first, last) of n that thread t of `threads` takes (inside a parallel region:
  // read-only). Equal ranges while the shares are not for `threads` threads.
  std::pair<std::size_t, std::size_t> range(std::size_t n, int t, int threads) const {
    const auto at = [&](int k) {
      if (std::size_t(threads) + 1 != bound_.size())
        return n * std::size_t(k) / std::size_t(threads);
      return std::min(n, std::size_t(bound_[std::size_t(k)] * double(n) + 0.5));
    };
    return {at(t), t + 1 == threads ? n : at(t + 1)};
  }

  // Thread t spent `seconds` on its range of the pass (each thread writes only its own slot,
  // a cache line of its own).
  void record(int t, int threads, double seconds) {
    if (std::size_t(threads) + 1 == bound_.size()) busy_[std::size_t(t)].seconds += seconds;
  }

  // This thread's range of n items inside a parallel region, with the time it started on them:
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
  void done(const Mine& m) { record(m.thread, m.threads, omp_get_wtime() - m.start); }

  // Between passes (outside any parallel region): new widths from the recorded times, each
  // thread's speed (width / seconds) giving its share, moved halfway towards it so one noisy
  // measurement does not swing the split; then the times start afresh. `threads` is the count the
  // next passes run with: a different count starts from equal shares.
  void rebalance(int threads) {
    const auto T = std::size_t(threads);
    if (T + 1 != bound_.size()) {
      bound_.resize(T + 1);
      for (std::size_t k = 0; k <= T; ++k)
        bound_[k] = double(k) / double(T);
      busy_.assign(T, {});
      return;
    }
    if (adaptive && T > 1 &&
        std::all_of(busy_.begin(), busy_.end(), [](const Busy& b) { return b.seconds > 0; })) {
      std::vector<double> width(T), speed(T);
      double total = 0;
      for (std::size_t k = 0; k < T; ++k) {
        width[k] = bound_[k + 1] - bound_[k];
        total += speed[k] = width[k] / busy_[k].seconds;
      }
      double at = 0;
      for (std::size_t k = 0; k < T; ++k) {
        // At least a twentieth of an equal share: a thread's speed stays measurable.
        const double target = std::max(speed[k] / total, min_share / double(T));
        bound_[k] = at;
        at += width[k] + 0.5 * (target - width[k]);
      }
      for (std::size_t k = 1; k < T; ++k)
        bound_[k] /= at; // the shares add up to 1 again
      bound_[T] = 1;
    }
    for (auto& b : busy_)
      b.seconds = 0;
  }

  // Fixed shares (widths, one per thread, normalised here), e.g. to check that results do not
  // depend on them; rebalance() keeps them while `adaptive` is off.
  void set(std::span<const double> widths) {
    double total = 0;
    for (double w : widths)
      total += w;
    bound_.assign(1, 0.0);
    for (double w : widths)
      bound_.push_back(bound_.back() + w / total);
    bound_.back() = 1;
    busy_.assign(widths.size(), {});
  }
  // Cumulative shares: thread t takes [bounds()[t], bounds()[t+1]) of the items.
  std::span<const double> bounds() const { return bound_; }

  bool adaptive = true;
  static constexpr double min_share = 0.05;

private:
  struct alignas(64) Busy {
    double seconds = 0;
  };
  std::vector<double> bound_;
  std::vector<Busy> busy_;
};

} // namespace dem
