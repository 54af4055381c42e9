#pragma once
// A parallel region that a single thread skips. libgomp runs `#pragma omp parallel` on one
// thread (OMP_NUM_THREADS=1, or an `if` clause false) as a team of one, whose closing barrier
// still releases its waiters by a futex system call: ~0.6 us on this project's VM, four per
// explicit step (drift, pair stage, planes, force sum), 4.6% of the 1-thread dry step at N = 1000
// (perf; strace: 3 futex calls per step; BENCHMARKS.md session 23). Called directly, the body sees
// what it would in a team of one (omp_get_thread_num() 0, omp_get_num_threads() 1; an orphaned
// `omp for` takes every iteration and its barrier returns at once).
#include <omp.h>

namespace dem {

// body() on every thread of a parallel region, or once on the calling thread when a team would
// have one thread (`parallel` false, or one thread available).
template <class F>
void on_threads(F&& body, bool parallel = true) {
  if (!parallel || omp_get_max_threads() == 1 || omp_in_parallel()) {
    body();
    return;
  }
#pragma omp parallel
  body();
}

} // namespace dem
