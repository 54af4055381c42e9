#pragma once
// One vocabulary for scalar and SIMD arithmetic, so each kernel is written once as a template on
// its value type B: B = float/double is the scalar reference path, B = xsimd::batch<T> the SIMD
// one.
#include <array>
#include <cmath>
#include <concepts>
#include <cstdint>
// GCC 12 warns, falsely, that the AVX-512 intrinsics read an uninitialised register (their
// _mm512_undefined_* placeholder; GCC bug 105593, fixed in later releases) wherever they are
// inlined: thousands of lines per build. The suppression covers the intrinsic headers only.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ < 13
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop
#else
#include <immintrin.h>
#endif
#include <type_traits>
#include <utility>
#include <xsimd/xsimd.hpp>

namespace dem {

// Integer type whose SIMD batch has as many lanes as batch<T> (xsimd gathers need this pairing).
template <std::floating_point T>
using index_t = std::conditional_t<sizeof(T) == 4, std::int32_t, std::int64_t>;

template <class B>
struct lanes {
  using scalar = B;
  using index = index_t<B>;
  static constexpr std::size_t width = 1;
};
template <class T, class A>
struct lanes<xsimd::batch<T, A>> {
  using scalar = T;
  using index = xsimd::batch<index_t<T>, A>;
  static constexpr std::size_t width = xsimd::batch<T, A>::size;
};
template <class B>
using scalar_of = typename lanes<B>::scalar;
template <class B>
using index_of = typename lanes<B>::index;

namespace simd {
template <std::floating_point T>
inline T sqrt(T x) {
  return std::sqrt(x);
}
template <std::floating_point T>
inline T log(T x) {
  return std::log(x);
}
template <std::floating_point T>
inline T abs(T x) {
  return std::abs(x);
}
template <std::floating_point T>
inline T max(T a, T b) {
  return a > b ? a : b;
}
template <std::floating_point T>
inline T min(T a, T b) {
  return a < b ? a : b;
}
template <std::floating_point T>
inline T round_nearest(T x) {
  return std::nearbyint(x);
}
template <std::floating_point T>
inline T select(bool c, T a, T b) {
  return c ? a : b;
}
// Whether any (all) lanes of a comparison hold.
inline bool any(bool c) { return c; }
inline bool all(bool c) { return c; }

template <class T, class A>
inline auto sqrt(const xsimd::batch<T, A>& x) {
  return xsimd::sqrt(x);
}
template <class T, class A>
inline auto log(const xsimd::batch<T, A>& x) {
  return xsimd::log(x);
}
template <class T, class A>
inline auto abs(const xsimd::batch<T, A>& x) {
  return xsimd::abs(x);
}
template <class T, class A>
inline auto max(const xsimd::batch<T, A>& a, const xsimd::batch<T, A>& b) {
  return xsimd::max(a, b);
}
template <class T, class A>
inline auto min(const xsimd::batch<T, A>& a, const xsimd::batch<T, A>& b) {
  return xsimd::min(a, b);
}
template <class T, class A>
inline auto round_nearest(const xsimd::batch<T, A>& x) {
  return xsimd::nearbyint(x);
}
template <class T, class A>
inline auto select(const xsimd::batch_bool<T, A>& c, const xsimd::batch<T, A>& a,
                   const xsimd::batch<T, A>& b) {
  return xsimd::select(c, a, b);
}
template <class T, class A>
inline bool any(const xsimd::batch_bool<T, A>& c) {
  return xsimd::any(c);
}
template <class T, class A>
inline bool all(const xsimd::batch_bool<T, A>& c) {
  return xsimd::all(c);
}

// The shortest periodic image of a separation d along an axis of length L (inv_L = 1/L, kept by
// callers that use it for many separations: a multiply instead of a division each).
template <class V, std::floating_point T>
inline V nearest_image(const V& d, T L, T inv_L) {
  return d - V(L) * round_nearest(d * V(inv_L));
}

// The lanes of a comparison as bits (lane l: bit l); a scalar comparison is lane 0.
inline std::uint32_t lane_bits(bool c) { return c; }
template <class T, class A>
inline std::uint32_t lane_bits(const xsimd::batch_bool<T, A>& c) {
  // AVX-512: the comparison is a mask register. (Asked of the architecture, not of the register
  // type: an AVX2 register type as a template argument loses its attributes, and GCC warns.)
  if constexpr (std::is_base_of_v<xsimd::avx512f, A>) {
    return std::uint32_t(typename xsimd::batch_bool<T, A>::register_type(c));
  } else {
    constexpr std::size_t W = xsimd::batch_bool<T, A>::size;
    alignas(64) bool lane[W];
    c.store_aligned(lane);
    std::uint32_t bits = 0;
    for (std::size_t l = 0; l < W; ++l)
      bits |= std::uint32_t(lane[l]) << l;
    return bits;
  }
}

// Loads: contiguous (pair arrays) and indexed (particle arrays gathered through pair indices).
template <class B, class S>
inline B load(const S* p) {
  if constexpr (std::is_arithmetic_v<B>)
    return *p;
  else
    return B::load_unaligned(p);
}
// Interaction lists store their indices in 32 bits: half the bytes of the 64-bit lanes that
// double gathers take. A load widens them to the lanes of I.
using list_index = std::int32_t;
template <class I>
inline I load_index(const list_index* p) {
  if constexpr (std::is_arithmetic_v<I>) {
    return I(*p);
  } else if constexpr (std::is_same_v<typename I::value_type, list_index>) {
    return I::load_unaligned(p);
  } else {
#if defined(__AVX512F__)
    if constexpr (I::size == 8)
      return I(_mm512_cvtepi32_epi64(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p))));
#endif
#if defined(__AVX2__)
    if constexpr (I::size == 4)
      return I(_mm256_cvtepi32_epi64(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p))));
#endif
    return I::load_unaligned(p); // xsimd's converting load
  }
}
template <class B, class S>
inline void store(S* p, const B& v) {
  if constexpr (std::is_arithmetic_v<B>)
    *p = v;
  else
    v.store_unaligned(p);
}
// base[idx[l]] = v[l] for every lane l (lanes with the same index store the same value here).
template <class B, class S, class I>
inline void scatter(S* base, const I& idx, const B& v) {
  if constexpr (std::is_arithmetic_v<B>) {
    base[idx] = v;
  } else {
#if defined(__AVX512F__)
    if constexpr (std::is_same_v<S, float> && B::size == 16)
      return _mm512_i32scatter_ps(base, idx, v, sizeof(float));
    if constexpr (std::is_same_v<S, double> && B::size == 8)
      return _mm512_i64scatter_pd(base, idx, v, sizeof(double));
#endif
    alignas(64) S value[B::size];
    alignas(64) typename I::value_type at[B::size];
    v.store_aligned(value), idx.store_aligned(at);
    for (std::size_t l = 0; l < B::size; ++l)
      base[at[l]] = value[l];
  }
}
// Rows to records, store_records: record(l)[i] = rows[i][l] for every lane l, so a reader of one
// lane finds its R values side by side (one vector load) instead of in R arrays; record(l) is where
// lane l's record starts (consecutive records, or records anywhere). AVX-512 double with R = 8 is
// an 8x8 transpose in registers (24 shuffles, 8 full-line stores); other widths go through a
// buffer. B = T: one record.
template <std::size_t R, class B, class Where>
inline void store_records(Where&& record, const std::array<B, R>& rows) {
  using S = std::remove_pointer_t<decltype(record(std::size_t(0)))>;
  if constexpr (std::is_arithmetic_v<B>) {
    S* dst = record(0);
    for (std::size_t i = 0; i < R; ++i)
      dst[i] = rows[i];
  } else {
#if defined(__AVX512F__)
    if constexpr (std::is_same_v<S, double> && B::size == 8 && R == 8) {
      __m512d t[8], u[8];
      for (int i = 0; i < 8; i += 2) // pairs of rows interleaved within 128-bit lanes
        t[i] = _mm512_unpacklo_pd(rows[i], rows[i + 1]),
        t[i + 1] = _mm512_unpackhi_pd(rows[i], rows[i + 1]);
      for (int i = 0; i < 8; i += 4) // 128-bit lanes 0, 2 and 1, 3 of row pairs (i, i + 2)
        for (int h = 0; h < 2; ++h)
          u[i + h] = _mm512_shuffle_f64x2(t[i + h], t[i + h + 2], 0x88),
                u[i + h + 2] = _mm512_shuffle_f64x2(t[i + h], t[i + h + 2], 0xdd);
      for (std::size_t l = 0; l < 4; ++l) { // records l and l + 4 from row quads 0-3 and 4-7
        _mm512_storeu_pd(record(l), _mm512_shuffle_f64x2(u[l], u[l + 4], 0x88));
        _mm512_storeu_pd(record(l + 4), _mm512_shuffle_f64x2(u[l], u[l + 4], 0xdd));
      }
      return;
    }
#endif
    alignas(64) S buf[R][B::size];
    for (std::size_t i = 0; i < R; ++i)
      rows[i].store_aligned(buf[i]);
    for (std::size_t l = 0; l < B::size; ++l) {
      S* dst = record(l);
      for (std::size_t i = 0; i < R; ++i)
        dst[i] = buf[i][l];
    }
  }
}
// store_transposed: consecutive records from dst, record l at dst + l * R.
template <std::size_t R, class B, class S>
inline void store_transposed(S* dst, const std::array<B, R>& rows) {
  store_records<R>([dst](std::size_t l) { return dst + l * R; }, rows);
}
template <class B, class S, class I>
[[gnu::always_inline]] inline B gather(const S* base, const I& idx);
// A batch of a full register whose lane l is lane(l): GCC emits a scalar load per lane and
// inserts (AVX-512 doubles: vmovsd, vmovhpd, vinsertf128, vinsertf64x4), no round trip through
// the stack. Written with the insert intrinsics, GCC 12 warned of their undefined pass-through
// operands (-Wmaybe-uninitialized) thousands of times. assembles_lanes<B>: whether this build
// has that for B.
template <class B>
constexpr bool assembles_lanes =
#if defined(__AVX512F__)
    B::size * sizeof(typename B::value_type) == 64;
#elif defined(__AVX2__)
    B::size * sizeof(typename B::value_type) == 32;
#else
    false;
#endif
template <class B, class F>
[[gnu::always_inline]] inline B from_lanes(F&& lane) {
  static_assert(assembles_lanes<B>);
  constexpr bool single = std::is_same_v<typename B::value_type, float>;
  constexpr std::size_t top = B::size - 1;
  // _mm*_set_* take the lanes from the highest down (GCC's _mm512_setr_* are macros, which a pack
  // cannot expand into).
  return [&]<std::size_t... l>(std::index_sequence<l...>) {
#if defined(__AVX512F__)
    if constexpr (single)
      return B(_mm512_set_ps(lane(top - l)...));
    else
      return B(_mm512_set_pd(lane(top - l)...));
#elif defined(__AVX2__)
    if constexpr (single)
      return B(_mm256_set_ps(lane(top - l)...));
    else
      return B(_mm256_set_pd(lane(top - l)...));
#endif
  }
  (std::make_index_sequence<B::size>{});
}
// Lane l reads base[at[l]], the B::size indices in memory (a list's own, or a batch's copy of
// them), lane by lane: a scalar load per lane, assembled by inserts (from_lanes). On this
// project's machine (AMD EPYC, family 26) that beat the hardware gather: on AVX-512 3.4 against
// 5.0 ns for 8 doubles in a loop, and the sheared cell of issue 5 ran 8% faster; reading the
// indices from memory rather than out of an index register saved their extraction (BENCHMARKS.md
// session 24). On AVX2 (the x86-64-v3 build on the same core) the pair kernels ran 9-30% faster
// than with `vgatherdps`/`vgatherqpd` (session 27). Always inlined: out of line (GCC's choice in
// the implicit step's mat-vec) each gather was a call.
template <class B, class S, class J>
[[gnu::always_inline]] inline B gather_at(const S* base, const J* at) {
  if constexpr (std::is_arithmetic_v<B>) {
    return base[at[0]];
  } else {
    if constexpr (assembles_lanes<B>)
      return from_lanes<B>([&](std::size_t l) { return base[at[l]]; });
    if constexpr (std::is_same_v<J, list_index>)
      return gather<B>(base, load_index<index_of<B>>(at));
    else
      return gather<B>(base, index_of<B>::load_unaligned(at));
  }
}
// Lane l reads base[idx[l]]: as gather_at on AVX-512 (the indices stored first); the hardware
// gather on AVX2 (its one caller with indices in a register, the material table of a
// multi-material model, reads a few lines that stay in L1; not measured lane by lane). xsimd 8.1's
// own gather (a broadcast and a blend per lane) made the pair kernels 1.2-10x slower
// (BENCHMARKS.md, "The gather fix").
template <class B, class S, class I>
[[gnu::always_inline]] inline B gather(const S* base, const I& idx) {
  if constexpr (std::is_arithmetic_v<B>) {
    return base[idx];
  } else {
#if defined(__AVX512F__)
    if constexpr (assembles_lanes<B>) {
      alignas(64) index_t<S> i[B::size];
      idx.store_aligned(i);
      return gather_at<B>(base, +i);
    }
#endif
#if defined(__AVX2__)
    if constexpr (std::is_same_v<S, float> && B::size == 8)
      return B(_mm256_i32gather_ps(base, idx, sizeof(float)));
    if constexpr (std::is_same_v<S, double> && B::size == 4)
      return B(_mm256_i64gather_pd(base, idx, sizeof(double)));
#endif
    return B::gather(base, idx);
  }
}
// Lane l reads base[offset[l]] for offsets in [0, W): one load of base[0, W) and a permute
// within the register, for the batches that have one (AVX-512; AVX2 for 8 floats and, as pairs
// of floats, for 4 doubles). On this machine a hardware gather of 8 doubles took ~6x a load and a
// permute, the lane-by-lane gather ~5x (BENCHMARKS.md session 24).
template <class B>
constexpr bool permutes_in_register =
#if defined(__AVX512F__)
    lanes<B>::width * sizeof(scalar_of<B>) == 64 ||
#endif
#if defined(__AVX2__)
    lanes<B>::width * sizeof(scalar_of<B>) == 32 ||
#endif
    false;
template <class B, class S, class I>
[[gnu::always_inline]] inline B window(const S* base, const I& offset) {
  static_assert(permutes_in_register<B>, "a window needs a permute; gather instead");
#if defined(__AVX512F__)
  // The masked forms with all lanes on: GCC 12 warns of the unmasked forms' undefined source.
  if constexpr (std::is_same_v<S, double> && B::size == 8)
    return B(_mm512_maskz_permutexvar_pd(__mmask8(0xff), offset, _mm512_loadu_pd(base)));
  if constexpr (std::is_same_v<S, float> && B::size == 16)
    return B(_mm512_maskz_permutexvar_ps(__mmask16(0xffff), offset, _mm512_loadu_ps(base)));
#endif
#if defined(__AVX2__)
  if constexpr (std::is_same_v<S, float> && B::size == 8)
    return B(_mm256_permutevar8x32_ps(_mm256_loadu_ps(base), offset));
  if constexpr (std::is_same_v<S, double> && B::size == 4) {
    // Double k is floats 2k and 2k + 1: each 64-bit lane's index pair (2k, 2k + 1).
    const __m256i twice = _mm256_add_epi64(offset, offset);
    const __m256i pair = _mm256_or_si256(
        twice, _mm256_slli_epi64(_mm256_add_epi64(twice, _mm256_set1_epi64x(1)), 32));
    return B(
        _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(_mm256_loadu_pd(base)), pair)));
  }
#endif
}
} // namespace simd
} // namespace dem
