#pragma once
// The candidate test of the pair-list build: for particle i and a run of consecutive storage slots
// [j0, j1) (neighbour cells that follow each other in storage), which j are within reach, and which
// of those touch i. Particles are sorted by cell with x fastest, so a row of three neighbour cells
// is one run of ~10 slots: the test runs over the run in SIMD lanes (contiguous loads, no gathers),
// and a scalar loop, the reference path, takes the slots no full batch covers.
#include "core/box.hpp"
#include "core/particles.hpp"
#include "core/simd.hpp"
#include <bit>
#include <utility>
#include <vector>

namespace dem {

template <std::floating_point T>
class PairSearch {
public:
  using index = index_t<T>;
  using Entries = std::vector<std::pair<index, index>>;

  // extra: how far past contact (m) a pair is listed, the model's gap range plus the skin.
  PairSearch(const Particles<T>& p, const Box<T>& box, T extra)
      : x_(p.x.data()), y_(p.y.data()), z_(p.z.data()), radius_(p.radius.data()),
        body_(p.body.data()), n_(p.size()), extra_(extra), image_(box) {}

  // Appends (i, j) for every j in [j0, j1) within reach of i to near (touching: centre distance
  // below r_i + r_j) or far, in increasing j. Particles of one rigid body are never listed.
  // Always inlined into the build loop (a call per run otherwise).
  [[gnu::always_inline]] void scan(index i, index j0, index j1, Entries& near, Entries& far) const {
    using B = xsimd::batch<T>;
    using I = xsimd::batch<index>;
    constexpr std::size_t W = B::size;
    const auto ui = std::size_t(i);
    auto j = std::size_t(j0);
    const auto end = std::size_t(j1);
    // Lanes past j1 (or of i's own body) are masked off; a batch never reads past the arrays.
    for (; j < end && j + W <= n_; j += W) {
      const B dx = image_(B(x_[ui]) - B::load_unaligned(x_ + j), 0);
      const B dy = image_(B(y_[ui]) - B::load_unaligned(y_ + j), 1);
      const B dz = image_(B(z_[ui]) - B::load_unaligned(z_ + j), 2);
      const B d2 = dx * dx + dy * dy + dz * dz;
      const B contact = B(radius_[ui]) + B::load_unaligned(radius_ + j);
      std::uint32_t listed = simd::lane_bits(within_reach(d2, contact, extra_));
      const std::uint32_t touching = simd::lane_bits(within_reach(d2, contact, T(0)));
      if (body_[ui] != free_body)
        listed &= ~simd::lane_bits(I::load_unaligned(body_ + j) == I(body_[ui]));
      if (end - j < W) listed &= (std::uint32_t(1) << (end - j)) - 1;
      for (; listed; listed &= listed - 1) {
        const int lane = std::countr_zero(listed);
        (touching >> lane & 1 ? near : far).emplace_back(i, index(j + std::size_t(lane)));
      }
    }
    for (; j < end; ++j) {
      if (body_[ui] != free_body && body_[ui] == body_[j]) continue;
      const T dx = image_(x_[ui] - x_[j], 0), dy = image_(y_[ui] - y_[j], 1),
              dz = image_(z_[ui] - z_[j], 2);
      const T d2 = dx * dx + dy * dy + dz * dz, contact = radius_[ui] + radius_[j];
      if (within_reach(d2, contact, extra_))
        (within_reach(d2, contact, T(0)) ? near : far).emplace_back(i, index(j));
    }
  }

private:
  const T *x_, *y_, *z_, *radius_;
  const index* body_;
  std::size_t n_;
  T extra_;
  NearestImages<T> image_;
};

} // namespace dem
