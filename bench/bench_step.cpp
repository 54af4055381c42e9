// Whole-step benchmarks: Engine::step() (kicks, drift, the rebuild when the skin is used up, pair
// and plane kernels, per-particle sums) on the shared scene of bench_scene.hpp.
//   step/<model>/<real>/n:N/threads:T
//   prune/<model>/double/n:6400/threads:1/margin_percent:P   (the prune margin, P % of the skin)
//   far/lubricated/double/n:6400/threads:T/every:K   (the far field beyond gap_min every K steps)
//   far_contact/lubricated/double/...                 (the same beyond contact, one shell)
//   far_shells/lubricated/double/n:6400/threads:T/every:7   (four shells: shear_cell's default)
// Each run starts from a copy of the relaxed scene (from N = 1e6 on, the scene itself:
// bench::relaxed_for_run) and steps on from there, so list rebuilds are
// included at the rate the dynamics calls for (reported as rebuilds/step).
#include "bench/bench_scene.hpp"
#include <algorithm>
#include <benchmark/benchmark.h>
#include <chrono>
#include <string>
#include <vector>

namespace {

using namespace dem;

// `channels`: every step keeps the force of each channel (contact, viscous) per interaction; the
// shear-cell driver keeps them only at the steps it measures, as the other runs here do.
// `third`: what a third argument sets: the prune margin in percent of the skin (0: no pruning;
// the other runs use the engine's default, a quarter), or the hold K of the far field (one shell,
// Engine::far_field) beyond the scene's gap_min or beyond contact (shear_cell's far_field_gap,
// its default 0), or of the first of the four shells shear_cell's auto holds in this scene
// (far_field_shells = 4; the others' holds as auto takes them, far_shells_of).
enum class Third { none, margin_percent, far_every, far_every_contact, far_shells };

// The four shells shear_cell holds in this scene with the first held for `first` steps
// (far_field_shells = 4, far_field_every = first, far_field_gap = 0), by its rule (held_shells,
// with the lubrication limit of the smallest spheres, PitoisLubrication::explicit_limit_s). Its
// auto holds the first for 7 steps (eta = 0.1 Pa s, dt = 3.6 us, gap_min = 0.125 mm, d_min =
// 1 mm: the largest K within half its limit, 52.7 us), then shell s from 2^s gap_min for 7 times
// its limit over the first's: K = 7, 9, 15 and 42.
template <class T, class M>
std::vector<FarShell<T>> far_shells_of(const Engine<T, M>& e, int first) {
  const auto& lub = e.model.template get<PitoisLubrication<T>>();
  const auto limit_s = [&](double gap) {
    return lub.explicit_limit_s(bench::d_min, bench::density, gap);
  };
  return held_shells<T>(0, double(lub.gap_min), double(lub.gap_max), 4, first, double(e.dt),
                        limit_s);
}
template <class T, class M, DampingScheme scheme = DampingScheme::explicit_verlet,
          bool channels = false, Third third = Third::none>
void BM_Step(benchmark::State& state) {
  const auto n = std::size_t(state.range(0));
  constexpr bool far =
      third == Third::far_every || third == Third::far_every_contact || third == Third::far_shells;
  const auto far_field_of = [&](const auto& e) {
    const int k = int(state.range(2));
    if (third == Third::far_shells) return far_shells_of(e, k);
    const T gap_min = e.model.template get<PitoisLubrication<T>>().gap_min;
    return std::vector<FarShell<T>>{{third == Third::far_every ? gap_min : T(0), k}};
  };
  const auto far_field = [&](auto& e) { e.far_field = far_field_of(e); };
  // A memory scene with the far field relaxes with it, so that its peak RSS is a far-field run's
  // (the scene relaxed without it held the whole lubricated list).
  std::unique_ptr<Engine<T, M>> scene;
  if constexpr (far)
    if (n >= bench::memory_scene_n) scene = bench::build_relaxed<T, M>(n, far_field);
  if (!scene) scene = bench::relaxed_for_run<T, M>(n);
  omp_set_num_threads(int(state.range(1)));
  Engine<T, M>& e = *scene;
  // Rebuilds the relaxation of the scene needed (beyond setup's), over its relax steps: the
  // rebuild rate of this scene when the timed window is too short to contain one.
  const double relax_rebuilds = double(e.neighbors.rebuild_count() - 1),
               relax_steps = double(e.step_count);
  if (scheme != e.damping_scheme) e.damping_scheme = scheme, e.setup(); // with damping terms
  if (third == Third::margin_percent) e.prune_margin_of_skin = T(state.range(2)) / 100, e.setup();
  if constexpr (far) // a memory scene relaxed with its far field has it set up already
    if (e.far_field != far_field_of(e)) far_field(e), e.setup();
  e.keep_channel_forces(channels);
  const auto rebuilds0 = e.neighbors.rebuild_count(), prunes0 = e.neighbors.prune_count();
  // The wall time of each step without list upkeep (no rebuild, no prune), for the steady cost
  // apart from the upkeep, whose share in a short window depends on whether one falls in it. The
  // median: with the far field it also leaves out most of the steps that evaluate a far shell.
  std::vector<double> steady_s;
  steady_s.reserve(std::size_t(state.max_iterations));
  const auto upkeeps = [&] { return e.neighbors.rebuild_count() + e.neighbors.prune_count(); };
  for (auto _ : state) {
    const auto upkeeps0 = upkeeps();
    const auto t0 = std::chrono::steady_clock::now();
    e.step();
    benchmark::ClobberMemory();
    const std::chrono::duration<double> took = std::chrono::steady_clock::now() - t0;
    if (upkeeps() == upkeeps0) steady_s.push_back(took.count());
  }
  const double steps = double(state.iterations());
  state.counters["rebuilds/step"] = double(e.neighbors.rebuild_count() - rebuilds0) / steps;
  state.counters["prunes/step"] = double(e.neighbors.prune_count() - prunes0) / steps;
  // The memory scenes (peak RSS): two more rebuilds, untimed, so the peak includes what a long
  // run's rebuild holds beside its lists (these runs are too short to rebuild on their own).
  if (n >= bench::memory_scene_n)
    for (int k = 0; k < 2; ++k)
      e.rebuild_lists(), e.compute_forces();
  state.counters["steps/s"] = benchmark::Counter(steps, benchmark::Counter::kIsRate);
  state.counters["particle-steps/s"] =
      benchmark::Counter(steps * double(n), benchmark::Counter::kIsRate);
  state.counters["ns/particle-step"] = benchmark::Counter(
      steps * double(n) * 1e-9, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  if (!steady_s.empty()) { // the median steady step
    const auto mid = steady_s.begin() + std::ptrdiff_t(steady_s.size() / 2);
    std::nth_element(steady_s.begin(), mid, steady_s.end());
    state.counters["steady_ns/particle-step"] = *mid * 1e9 / double(n);
  }
  state.counters["pairs/particle"] = double(e.neighbors.pairs.size()) / double(n);
  if (far) {
    double far_pairs = 0;
    for (const auto& shell : e.neighbors.far_pairs)
      far_pairs += double(shell.size());
    state.counters["far_pairs/particle"] = far_pairs / double(n);
  }
  state.counters["candidates/particle"] = double(e.neighbors.candidate_count()) / double(n);
  if (scheme == DampingScheme::backward_euler)
    state.counters["cg_iterations"] = double(e.implicit.iterations); // of the last half-kick
  state.counters["relax_rebuilds"] = relax_rebuilds;
  state.counters["relax_steps"] = relax_steps;
}

template <class Fn>
benchmark::internal::Benchmark* reg(const std::string& name, Fn fn,
                                    const std::vector<std::string>& args = {"n", "threads"}) {
  return benchmark::RegisterBenchmark(name.c_str(), fn)
      ->ArgNames(args)
      ->UseRealTime()
      ->Unit(benchmark::kMillisecond);
}

[[maybe_unused]] const bool registered = [] {
  for (int threads : {1, 2}) {
    reg("step/dry/float", BM_Step<float, Dry<float>>)->Args({6400, threads});
    reg("step/dry/double", BM_Step<double, Dry<double>>)->Args({6400, threads});
    reg("step/dry_frictionless/double", BM_Step<double, DryFrictionless<double>>)
        ->Args({6400, threads});
    reg("step/lubricated/float", BM_Step<float, Lubricated<float>>)->Args({6400, threads});
    reg("step/lubricated/double", BM_Step<double, Lubricated<double>>)->Args({6400, threads});
    // What keeping the channel forces at every step costs (48 B per pair and step in double).
    reg("step/lubricated_channels/double",
        BM_Step<double, Lubricated<double>, DampingScheme::explicit_verlet, true>)
        ->Args({6400, threads});
    // The same step with lubrication by backward Euler (core/implicit_damping.hpp), at the
    // scene's eta = 0.1 Pa s and dt: the cost of the solve per step, not what it saves in dt.
    reg("step/lubricated_implicit/double",
        BM_Step<double, Lubricated<double>, DampingScheme::backward_euler>)
        ->Args({6400, threads});
  }
  // The prune margin (percent of the skin; 0: the skin's list unpruned), N = 6400, 1 thread.
  for (int percent : {0, 5, 10, 25}) {
    constexpr auto ev = DampingScheme::explicit_verlet;
    reg("prune/dry/double", BM_Step<double, Dry<double>, ev, false, Third::margin_percent>,
        {"n", "threads", "margin_percent"})
        ->Args({6400, 1, percent});
    reg("prune/lubricated/double",
        BM_Step<double, Lubricated<double>, ev, false, Third::margin_percent>,
        {"n", "threads", "margin_percent"})
        ->Args({6400, 1, percent});
  }
  // The far field held for K steps (multiple time stepping), N = 6400: step/lubricated is K = 1,
  // and K = 100000 holds past every window, so that it times the every-step part alone.
  // K = 7 is shear_cell's auto for this scene: the largest K dt within half the explicit
  // lubrication limit, 52.7 us at gap_min = 0.125 mm and eta = 0.1 Pa s, at dt = 3.6 us.
  constexpr auto ev = DampingScheme::explicit_verlet;
  for (int threads : {1, 2})
    for (int every : {2, 4, 7, 8, 16, 100000}) {
      reg("far/lubricated/double", BM_Step<double, Lubricated<double>, ev, false, Third::far_every>,
          {"n", "threads", "every"})
          ->Args({6400, threads, every});
      reg("far_contact/lubricated/double",
          BM_Step<double, Lubricated<double>, ev, false, Third::far_every_contact>,
          {"n", "threads", "every"})
          ->Args({6400, threads, every});
    }
  // The four shells shear_cell's auto holds in this scene (far_shells_of): the default.
  for (int threads : {1, 2})
    reg("far_shells/lubricated/double",
        BM_Step<double, Lubricated<double>, ev, false, Third::far_shells>,
        {"n", "threads", "every"})
        ->Args({6400, threads, 7});
  // Cost per particle-step against N (dry, double, 1 thread). The 1e6 scene takes a while to
  // build, so it runs a fixed number of steps: 288, twice its rebuild period (~150 steps; a
  // rebuild costs 5-8 steps there, a prune ~2), the window of scan/far below, so that
  // its upkeep is amortised at about the rate of the smaller N's longer windows.
  // On 1 and 2 threads, each from the same relaxed scene (at 1e6 built again for each run).
  for (int threads : {1, 2}) {
    for (int n : {1000, 8000, 64000})
      reg("scan/dry/double", BM_Step<double, Dry<double>>)->Args({n, threads});
    reg("scan/dry/double", BM_Step<double, Dry<double>>)->Args({1000000, threads})->Iterations(288);
  }
  // The same million-particle scene lubricated: with the dry run, the memory per particle
  // (peak RSS, README "Benchmarks") of each model.
  reg("scan/lubricated/double", BM_Step<double, Lubricated<double>>)
      ->Args({1000000, 1})
      ->Iterations(3);
  // And with the far field (the default four shells, the first held for K = 8 beyond contact):
  // its memory per particle.
  reg("scan/far/lubricated/double",
      BM_Step<double, Lubricated<double>, DampingScheme::explicit_verlet, false, Third::far_shells>,
      {"n", "threads", "every"})
      ->Args({1000000, 1, 8})
      ->Iterations(288); // 6 x the longest hold (8, 11, 18, 48): every shell evaluated again
  return true;
}();

} // namespace
