#pragma once
// A parallel region that a single thread skips. libgomp runs `#pragma omp parallel` on one
// thread (OMP_NUM_THREADS=1, or an `if` clause false) as a team of one, whose closing barrier
// wakes its waiters by a futex system call even when there are none (strace, 1-thread dry step
// at N = 1000: ~3 per step). On a kernel with page-table isolation and no PCID (this project's
// VM) a system call empties the TLB, and the next pass refills it, so the cost grows with the
// data touched (inferred: the VM exposes no TLB counters; the cost does grow with N): called
// directly, the 1-thread dry step ran 46 against 52 us at N = 1000 and 0.25
// against 0.27 ms at 6400, while the same bodies in a team of one ran as before (BENCHMARKS.md
// session 23). The body sees what it would in a team of one: omp_get_thread_num() 0,
// omp_get_num_threads() 1, and an orphaned `omp for` takes every iteration, its barrier
// returning at once. (The release build runs on libomp, CMakeLists.txt, whose team of one makes
// no system call; the sanitizer build and builds without libomp run on libgomp.)
#include <cstddef>
#include <omp.h>

namespace dem {

// body() on every thread of a parallel region, or once on the calling thread when that region's
// team would be this thread alone (`parallel` false, or one thread available) and the caller is
// not in a team of several. Inside such a team (a nested call) the region is opened as before, so
// that the body binds to a team of its own (with nesting off, a team of one) and not to the
// caller's, whose other threads do not reach its worksharing constructs.
template <class F>
void on_threads(F&& body, bool parallel = true) {
  if (omp_get_num_threads() == 1 && (!parallel || omp_get_max_threads() == 1)) {
    body();
    return;
  }
#pragma omp parallel if (parallel)
  body();
}

// f(i) for i in [0, n), the range split statically among the threads (on_threads).
template <class F>
void parallel_for(std::size_t n, F&& f) {
  on_threads([&] {
#pragma omp for schedule(static)
    for (std::size_t i = 0; i < n; ++i)
      f(i);
  });
}

} // namespace dem
