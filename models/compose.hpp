#pragma once
// Composition of force-model policies into one model type: each part writes its own channels, in
// order; the pair-list range is the largest gap any part acts at, so a dry scene keeps a short
// list. At most one part keeps per-pair history (it owns the 3-vector). The shipped variants are
// named here; the drivers choose among them once, at start-up.
#include "models/hertz_mindlin.hpp"
#include "models/pitois_lubrication.hpp"
#include <algorithm>
#include <tuple>

namespace dem {

template <class... Ms>
struct Compose {
  using real = typename std::tuple_element_t<0, std::tuple<Ms...>>::real;
  static constexpr int channels = (Ms::channels + ...);
  static constexpr bool has_history = (Ms::has_history || ...);
  static constexpr bool needs_rotation = (Ms::needs_rotation || ...);
  static_assert((int(Ms::has_history) + ...) <= 1, "at most one composed model may keep history");
  static constexpr std::array<std::string_view, channels> channel_names = [] {
    std::array<std::string_view, channels> n{};
    std::size_t k = 0;
    ((std::copy(Ms::channel_names.begin(), Ms::channel_names.end(), n.begin() + k),
      k += Ms::channels),
     ...);
    return n;
  }();

  // The part with a linear damping part (lubrication), if any, and the channel it writes.
  static_assert((int(LinearDamping<Ms>) + ...) <= 1, "at most one composed model may damp");
  static constexpr int damping_part = [] {
    int k = 0, found = -1;
    ((LinearDamping<Ms> ? found = k : 0, ++k), ...);
    return found;
  }();
  static constexpr int damping_channel = [] {
    constexpr int n[] = {Ms::channels...};
    int offset = 0;
    for (int k = 0; k < damping_part; ++k)
      offset += n[k];
    return damping_part < 0 ? -1 : offset;
  }();

  std::tuple<Ms...> parts;

  Compose() = default;
  explicit Compose(Ms... ms) : parts(std::move(ms)...) {}
  template <class M>
  M& get() {
    return std::get<M>(parts);
  }
  template <class M>
  const M& get() const {
    return std::get<M>(parts);
  }

  real max_gap() const {
    return std::apply([](const auto&... m) { return std::max({m.max_gap()...}); }, parts);
  }
  int material_count() const {
    return std::apply([](const auto&... m) { return std::max({m.material_count()...}); }, parts);
  }

  // The one channel written by the parts acting at gaps above `gap` (m), or -1
  // (NamesChannelBeyondGap): e.g. Lubricated's viscous channel above gap 0, where Hertz-Mindlin no
  // longer acts.
  int channel_beyond(real gap) const {
    constexpr int widths[] = {Ms::channels...};
    constexpr bool histories[] = {Ms::has_history...};
    const auto ranges = std::apply(
        [](const auto&... m) { return std::array<real, sizeof...(Ms)>{m.max_gap()...}; }, parts);
    int found = -1, acting = 0, offset = 0;
    for (std::size_t k = 0; k < sizeof...(Ms); ++k) {
      if (ranges[k] > gap) ++acting, found = widths[k] == 1 && !histories[k] ? offset : -1;
      offset += widths[k];
    }
    return acting == 1 ? found : -1;
  }

  template <class B>
  Damping<B> damping(const PairKinematics<B>& k) const requires(damping_part >= 0) {
    return std::get<std::size_t(damping_part)>(parts).damping(k);
  }

  template <class B>
  void evaluate(const PairKinematics<B>& k, Vec3<B>& history, ChannelForce<B>* out) const {
    const real range = max_gap();
    std::apply(
        [&](const auto&... m) {
          int offset = 0;
          ((evaluate_part(m, range, k, history, out + offset),
            offset += std::decay_t<decltype(m)>::channels),
           ...);
        },
        parts);
  }

private:
  // A part that acts on a shorter range than the list (the contact within a lubrication list) is
  // skipped for a block with no pair in its range: beyond its max_gap a model's force is zero and
  // its history reset (core/model.hpp), which is what `out` and the history then hold. With 2-4 %
  // of lubricated pairs in contact, ~80 % of 8-pair blocks skip Hertz-Mindlin.
  template <class M, class B>
  static void evaluate_part(const M& m, real range, const PairKinematics<B>& k, Vec3<B>& history,
                            ChannelForce<B>* out) {
    if (m.max_gap() < range && !simd::any(k.gap < B(m.max_gap()))) {
      if constexpr (M::has_history) history = Vec3<B>::zero();
      return;
    }
    m.evaluate(k, history, out);
  }
};

template <std::floating_point T>
using Dry = Compose<HertzMindlin<T>>;
template <std::floating_point T>
using Lubricated = Compose<HertzMindlin<T>, PitoisLubrication<T>>;
// mu_p = 0: no tangential contact force, hence no history and (dry) no rotation to integrate.
template <std::floating_point T>
using DryFrictionless = Compose<HertzMindlin<T, false>>;

} // namespace dem
