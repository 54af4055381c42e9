// Micro-benchmarks of the force kernels and of the list rebuild, on the shared scene of
// bench_scene.hpp at N = 6400 (a dense, relaxed, agitated packing; see that file).
//   pairs/<model>/<real>/<path>   evaluate_pairs on the Verlet list of the model's range
//   pairs/dry/<real>/simd_whole_blocks  the same with every block that has an entry in range
//                                 evaluated whole (InteractionForces::pick_sparse = false)
//   planes/dry/<real>/<path>      evaluate_planes on the particle-wall list
//   rebuild/<model>/<real>        NeighborList::rebuild (wrap, cell sort, permute, both lists,
//                                 history carry-over, per-particle incidence)
//   prune/<model>/<real>          NeighborList::prune (the candidates' test, the pruned list
//                                 with its history carried, per-particle incidence)
//   carry_history/<model>/<real>  CarriedHistory::take and give alone (a part of rebuild)
//   cellsort/<model>/<real>       CellList::sort alone;  permute/<real>: Particles::permute alone
// The argument is the OpenMP thread count (1 unless stated). Every pair kernel run restores the
// tangential history before each call (outside the timing), so each call sees the same state.
#include "bench/bench_scene.hpp"
#include <benchmark/benchmark.h>
#include <numeric>
#include <string>

namespace {

using namespace dem;
constexpr std::size_t n_particles = 6400;

template <class T>
const char* real_name() {
  return sizeof(T) == 4 ? "float" : "double";
}

void set_rate_counters(benchmark::State& state, double items_per_iter, const char* rate,
                       const char* per) {
  const double total = items_per_iter * double(state.iterations());
  state.counters[rate] = benchmark::Counter(total, benchmark::Counter::kIsRate);
  // kInvert gives seconds per item; scaling the count by 1e-9 gives nanoseconds.
  state.counters[per] =
      benchmark::Counter(total * 1e-9, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}

template <class T, class M>
void pair_mix_counters(benchmark::State& state, const Engine<T, M>& e) {
  const auto& l = e.neighbors.pairs;
  std::size_t contact = 0, lubricated = 0;
  for (std::size_t q = 0; q < l.size(); ++q) {
    const double gap =
        bench::pair_gap(e.particles, e.box, std::size_t(l.a[q]), std::size_t(l.b[q]));
    contact += gap < 0;
    lubricated += gap < double(e.model.max_gap());
  }
  state.counters["pairs"] = double(l.size());
  state.counters["contact_frac"] = double(contact) / double(l.size());
  state.counters["contacts/particle"] = 2.0 * double(contact) / double(e.particles.size());
  if (e.model.max_gap() > 0)
    state.counters["in_range_frac"] = double(lubricated) / double(l.size());
}

template <class T, class M, Path P, bool pick_sparse = true>
void BM_Pairs(benchmark::State& state) {
  const auto& e = bench::relaxed<T, M>(n_particles);
  omp_set_num_threads(int(state.range(0)));
  Interactions<T> list = e.neighbors.pairs;
  InteractionForces<T, M::channels, M::needs_rotation> out;
  out.pick_sparse = pick_sparse;
  // Sizes `out`, warms caches and sets the zero lanes as a running engine has them; each call
  // then starts from the history this call left (zero in every zero lane, as the lanes claim).
  evaluate_pairs<P>(e.model, e.particles, e.box, list, out, e.dt);
  const std::vector<T> hx = list.hx, hy = list.hy, hz = list.hz;
  for (auto _ : state) {
    state.PauseTiming();
    std::copy(hx.begin(), hx.end(), list.hx.begin());
    std::copy(hy.begin(), hy.end(), list.hy.begin());
    std::copy(hz.begin(), hz.end(), list.hz.begin());
    state.ResumeTiming();
    evaluate_pairs<P>(e.model, e.particles, e.box, list, out, e.dt);
    benchmark::DoNotOptimize(out.record.data());
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, double(list.size()), "pairs/s", "ns/pair");
  pair_mix_counters(state, e);
}

// The plane list is short (~ a few hundred entries); its history is left to evolve between calls
// (restoring it would cost more than the kernel); the SIMD path is branch-free either way.
template <class T, Path P>
void BM_Planes(benchmark::State& state) {
  using M = Dry<T>;
  const auto& e = bench::relaxed<T, M>(n_particles);
  omp_set_num_threads(int(state.range(0)));
  Interactions<T> list = e.neighbors.planes;
  const PlaneArrays<T> walls(e.planes);
  InteractionForces<T, M::channels, M::needs_rotation> out;
  evaluate_planes<P>(e.model, e.particles, walls, list, out, e.dt);
  for (auto _ : state) {
    evaluate_planes<P>(e.model, e.particles, walls, list, out, e.dt);
    benchmark::DoNotOptimize(out.record.data());
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, double(list.size()), "pairs/s", "ns/pair");
  std::size_t contact = 0;
  for (std::size_t q = 0; q < list.size(); ++q) {
    const auto k = std::size_t(list.a[q]);
    const auto& w = e.planes[std::size_t(list.b[q])];
    const double d = (double(e.particles.z[k]) - w.point[2]) * w.normal[2];
    contact += d < double(e.particles.radius[k]);
  }
  state.counters["pairs"] = double(list.size());
  state.counters["contact_frac"] = double(contact) / double(list.size());
}

// Rebuild on a copy of the relaxed state. The particles are already in cell order, so every call
// sorts to the identity order and rebuilds the same lists: each call does the full work.
template <class T, class M>
void BM_Rebuild(benchmark::State& state) {
  const auto& e = bench::relaxed<T, M>(n_particles);
  omp_set_num_threads(int(state.range(0)));
  Particles<T> p = e.particles;
  NeighborList<T> nl = e.neighbors;
  nl.rebuild(p, e.box, e.planes);
  for (auto _ : state) {
    nl.rebuild(p, e.box, e.planes);
    benchmark::DoNotOptimize(nl.pairs.a.data());
    benchmark::ClobberMemory();
  }
  state.counters["pairs"] = double(nl.pairs.size());
  state.counters["cells"] = double(nl.cells().cell_count());
  set_rate_counters(state, double(p.size()), "particles/s", "ns/particle");
}

// A prune at the relaxed scene's positions selects the same list again: each call does the full
// work (the test of every candidate, the history merge, the incidence).
template <class T, class M>
void BM_Prune(benchmark::State& state) {
  const auto& e = bench::relaxed<T, M>(n_particles);
  omp_set_num_threads(int(state.range(0)));
  NeighborList<T> nl = e.neighbors;
  if (!nl.pruning() || nl.candidate_count() <= nl.pairs.size()) {
    state.SkipWithError("the scene's list is not pruned");
    return;
  }
  for (auto _ : state) {
    nl.prune(e.particles, e.box);
    benchmark::DoNotOptimize(nl.pairs.a.data());
    benchmark::ClobberMemory();
  }
  state.counters["pairs"] = double(nl.pairs.size());
  state.counters["candidates"] = double(nl.candidate_count());
  set_rate_counters(state, double(nl.candidate_count()), "candidates/s", "ns/candidate");
}

template <class T, class M>
void BM_CellSort(benchmark::State& state) {
  const auto& e = bench::relaxed<T, M>(n_particles);
  omp_set_num_threads(int(state.range(0)));
  const auto& p = e.particles;
  const T r_max = *std::max_element(p.radius.begin(), p.radius.end());
  CellList<T> cells;
  cells.setup(e.box,
              NeighborList<T>::cell_range(r_max, e.neighbors.gap_range(), e.neighbors.skin()));
  for (auto _ : state) {
    auto order = cells.sort(p);
    benchmark::DoNotOptimize(order.data());
    benchmark::ClobberMemory();
  }
  state.counters["cells"] = double(cells.cell_count());
  set_rate_counters(state, double(p.size()), "particles/s", "ns/particle");
}

// The history carry-over of a rebuild alone (the live old entries keyed by ids and bucketed by
// the low id, then each new entry looked up in its bucket), old and new list being the relaxed
// scene's list.
template <class T, class M>
void BM_CarryHistory(benchmark::State& state) {
  const auto& e = bench::relaxed<T, M>(n_particles);
  omp_set_num_threads(int(state.range(0)));
  const Interactions<T>& old = e.neighbors.pairs;
  Interactions<T> fresh = old;
  CarriedHistory<T> carried;
  for (auto _ : state) {
    carried.take(old, e.particles.id, true);
    carried.give(fresh, e.particles.id, true);
    benchmark::DoNotOptimize(fresh.hx.data());
    benchmark::ClobberMemory();
  }
  std::size_t live = 0;
  for (std::size_t q = 0; q < old.size(); ++q)
    live += old.hx[q] != 0 || old.hy[q] != 0 || old.hz[q] != 0;
  state.counters["pairs"] = double(old.size());
  state.counters["live"] = double(live);
  set_rate_counters(state, double(old.size()), "pairs/s", "ns/pair");
}

template <class T>
void BM_Permute(benchmark::State& state) {
  const auto& e = bench::relaxed<T, Dry<T>>(n_particles);
  omp_set_num_threads(int(state.range(0)));
  Particles<T> p = e.particles;
  std::vector<index_t<T>> order(p.size());
  std::iota(order.begin(), order.end(), index_t<T>(0));
  for (auto _ : state) {
    p.permute(order);
    benchmark::DoNotOptimize(p.x.data());
    benchmark::ClobberMemory();
  }
  set_rate_counters(state, double(p.size()), "particles/s", "ns/particle");
}

template <class Fn>
benchmark::internal::Benchmark* reg(const std::string& name, Fn fn) {
  return benchmark::RegisterBenchmark(name.c_str(), fn)
      ->ArgName("threads")
      ->UseRealTime()
      ->Unit(benchmark::kMicrosecond);
}

template <class T>
void register_real() {
  const std::string r = real_name<T>();
  reg("pairs/dry/" + r + "/scalar", BM_Pairs<T, Dry<T>, Path::scalar>)->Arg(1);
  auto* dry_simd = reg("pairs/dry/" + r + "/simd", BM_Pairs<T, Dry<T>, Path::simd>)->Arg(1);
  reg("pairs/dry/" + r + "/simd_whole_blocks", BM_Pairs<T, Dry<T>, Path::simd, false>)->Arg(1);
  if constexpr (sizeof(T) == 8) dry_simd->Arg(2);
  reg("pairs/lubricated/" + r + "/scalar", BM_Pairs<T, Lubricated<T>, Path::scalar>)->Arg(1);
  reg("pairs/lubricated/" + r + "/simd", BM_Pairs<T, Lubricated<T>, Path::simd>)->Arg(1);
  reg("planes/dry/" + r + "/scalar", BM_Planes<T, Path::scalar>)->Arg(1);
  reg("planes/dry/" + r + "/simd", BM_Planes<T, Path::simd>)->Arg(1);
  reg("rebuild/dry/" + r, BM_Rebuild<T, Dry<T>>)->Arg(1)->Arg(2);
  reg("rebuild/lubricated/" + r, BM_Rebuild<T, Lubricated<T>>)->Arg(1)->Arg(2);
  reg("prune/dry/" + r, BM_Prune<T, Dry<T>>)->Arg(1)->Arg(2);
  reg("prune/lubricated/" + r, BM_Prune<T, Lubricated<T>>)->Arg(1)->Arg(2);
  reg("carry_history/dry/" + r, BM_CarryHistory<T, Dry<T>>)->Arg(1)->Arg(2);
  reg("carry_history/lubricated/" + r, BM_CarryHistory<T, Lubricated<T>>)->Arg(1)->Arg(2);
  reg("cellsort/dry/" + r, BM_CellSort<T, Dry<T>>)->Arg(1);
  reg("cellsort/lubricated/" + r, BM_CellSort<T, Lubricated<T>>)->Arg(1);
  reg("permute/" + r, BM_Permute<T>)->Arg(1)->Arg(2);
}

// bench/CMakeLists.txt compiles this file once per real type (DEM_BENCH_REAL), so that each kernel
// is compiled in a translation unit like the drivers' and gets the same inlining: with xsimd 8.1,
// whether GCC inlines the emulated gathers' mask construction depends on the size of the unit, and
// with all the kernels in one unit the dry double SIMD kernel ran ~2x slower than in the drivers
// (measured before core/simd.hpp called the hardware gathers; kept so the units stay driver-like).
[[maybe_unused]] const bool registered = [] {
#ifdef DEM_BENCH_REAL
  register_real<DEM_BENCH_REAL>();
#else
  register_real<float>();
  register_real<double>();
#endif
  return true;
}();

} // namespace
