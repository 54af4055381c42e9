// Scene: 2000 random polydisperse spheres at phi ~ 0.55 with random velocities and spins, walls as
// planes, lubricated model. Claim: the SIMD kernels give the scalar reference results to a few ulp
// (float and double): every force and torque component, relative to the magnitude of its vector.
#include "models/compose.hpp"
#include "scenes.hpp"
#include <doctest/doctest.h>

using namespace dem;

TEST_CASE_TEMPLATE("SIMD pair and plane kernels equal the scalar reference to a few ulp", T, float,
                   double) {
  Material m{"glass", 1e7, 0.3, 2650, 0.7, 0.5};
  PitoisLubrication<T> lub{.viscosity = T(0.1),
                           .gap_min = T(1.25e-4),
                           .gap_max = T(1.25e-3),
                           .coating_volume = T(3e-11)};
  Engine<T, Lubricated<T>> e(Lubricated<T>(HertzMindlin<T>({m}, {}), lub));
  test::random_spheres(e.particles, e.box, 2000, 0.55, 9);
  std::mt19937_64 rng(2);
  std::normal_distribution<double> g(0, 0.05);
  for (std::size_t k = 0; k < e.particles.size(); ++k) {
    e.particles.vx[k] = T(g(rng)), e.particles.vy[k] = T(g(rng)), e.particles.vz[k] = T(g(rng));
    e.particles.wx[k] = T(100 * g(rng)), e.particles.wz[k] = T(100 * g(rng));
  }
  e.planes = {Plane<T>{{0, 0, 0}, {0, 0, 1}, 0}, Plane<T>{{0, 0, e.box.upper[2]}, {0, 0, -1}, 0}};
  e.dt = T(1e-6);
  e.setup();
  // Give every pair a tangential history so the spring path is exercised too.
  auto& pl = e.neighbors.pairs;
  for (std::size_t q = 0; q < pl.size(); ++q)
    pl.hx[q] = T(1e-6), pl.hy[q] = T(-2e-6), pl.hz[q] = T(5e-7);
  auto hist = pl;
  auto plane_hist = e.neighbors.planes;
  InteractionForces<T, 2> simd_f, scalar_f, simd_w, scalar_w;
  evaluate_pairs<Path::simd>(e.model, e.particles, e.box, pl, simd_f, e.dt);
  evaluate_pairs<Path::scalar>(e.model, e.particles, e.box, hist, scalar_f, e.dt);
  PlaneArrays<T> walls(e.planes);
  evaluate_planes<Path::simd>(e.model, e.particles, walls, e.neighbors.planes, simd_w, e.dt);
  evaluate_planes<Path::scalar>(e.model, e.particles, walls, plane_hist, scalar_w, e.dt);

  // sqrt is exact in both paths; xsimd's log differs from libm by <= 2 ulp; the compiler may fuse
  // multiply-adds differently in the two. Each force passes through ~20 roundings (32 ulp of its
  // magnitude), except that the gap = |r| - R_i - R_j cancels: its rounding (~4 ulp of |r|) is
  // amplified by |r|/|gap| in the overlap (Hertz ~ delta^1.5) and by |r|/max(gap, gap_min) in
  // the lubrication gap. The bound is 32 ulp times (1 + that amplification).
  const double eps = std::numeric_limits<T>::epsilon();
  auto amplification = [&](const Interactions<T>& list, std::size_t q, bool plane) {
    const auto i = std::size_t(list.a[q]);
    double dist, gap;
    if (plane) {
      const auto& w = e.planes[std::size_t(list.b[q])];
      dist = std::abs(double(e.particles.z[i]) - w.point[2]);
      gap = dist - e.particles.radius[i];
    } else {
      const auto j = std::size_t(list.b[q]);
      const double dx = e.box.minimum_image(e.particles.x[i] - e.particles.x[j], 0),
                   dy = e.box.minimum_image(e.particles.y[i] - e.particles.y[j], 1),
                   dz = double(e.particles.z[i]) - e.particles.z[j];
      dist = std::sqrt(dx * dx + dy * dy + dz * dz);
      gap = dist - e.particles.radius[i] - e.particles.radius[j];
    }
    const double g = gap < 0 ? -gap : std::max(gap, 1.25e-4);
    return 1 + std::max(dist, 1e-3) / g;
  };
  auto compare = [&](const auto& a, const auto& b, const Interactions<T>& list, bool plane) {
    std::size_t contacts = 0;
    for (std::size_t q = 0; q < list.size(); ++q) {
      const double tol = 32 * eps * amplification(list, q, plane);
      // Each channel, then the record the sum reads: the channels' total, the moment, half the gap.
      const auto close = [&](const Vec3<T>& u, const Vec3<T>& v) {
        const double mag = std::hypot(u.x, u.y, u.z);
        CHECK(std::abs(double(u.x) - v.x) <= tol * mag);
        CHECK(std::abs(double(u.y) - v.y) <= tol * mag);
        CHECK(std::abs(double(u.z) - v.z) <= tol * mag);
        return mag > 0;
      };
      Vec3<T> total = Vec3<T>::zero();
      for (int c = 0; c < 2; ++c)
        contacts += close(a.force(c, q), b.force(c, q)), total += a.force(c, q);
      close(a.total_force(q), total);
      close(a.moment(q), b.moment(q));
      // Half the gap |r| - R_i - R_j where the pair is in range (out of range either path may
      // store zero: its lever multiplies a zero moment): its rounding is a few ulp of |r|, and |r|
      // of a listed pair is below 1 cm here (diameters of millimetres, gap_max 1.25 mm).
      if (total.x != 0 || total.y != 0 || total.z != 0)
        CHECK(std::abs(double(a.half_gap(q)) - b.half_gap(q)) <= 32 * eps * 1e-2);
    }
    return contacts;
  };
  CHECK(compare(simd_f, scalar_f, pl, false) > 100);
  CHECK(compare(simd_w, scalar_w, e.neighbors.planes, true) > 5);
  for (std::size_t q = 0; q < pl.size(); ++q) {
    const double hm = std::hypot(pl.hx[q], pl.hy[q], pl.hz[q]);
    const double bound = 32 * eps * amplification(pl, q, false) * hm;
    CHECK(std::abs(double(pl.hx[q]) - hist.hx[q]) <= bound);
    CHECK(std::abs(double(pl.hy[q]) - hist.hy[q]) <= bound);
    CHECK(std::abs(double(pl.hz[q]) - hist.hz[q]) <= bound);
  }
}

// Claim: simd::store_transposed lays rows out as records, dst[l * R + i] = rows[i][l], for each
// SIMD width and record width the pair stage uses (the in-register AVX-512 transpose and the
// buffered one). Exact: it only moves values.
TEST_CASE_TEMPLATE("store_transposed writes lane l of row i to record l, slot i", T, float,
                   double) {
  using B = xsimd::batch<T>;
  constexpr std::size_t W = B::size;
  const auto check = [&]<std::size_t R>(std::integral_constant<std::size_t, R>) {
    std::array<B, R> rows;
    for (std::size_t i = 0; i < R; ++i) {
      alignas(64) T v[W];
      for (std::size_t l = 0; l < W; ++l)
        v[l] = T(100 * i + l);
      rows[i] = B::load_aligned(v);
    }
    alignas(64) T dst[R * W];
    simd::store_transposed<R>(dst, rows);
    for (std::size_t l = 0; l < W; ++l)
      for (std::size_t i = 0; i < R; ++i)
        CHECK(dst[l * R + i] == T(100 * i + l));
  };
  check(std::integral_constant<std::size_t, 8>{});
  check(std::integral_constant<std::size_t, 4>{});
}

// Claim: simd::store_records puts lane l's record wherever record(l) points (the picked batches
// of the pair stage write records of entries anywhere in the list), simd::scatter writes lane l
// to base[idx[l]], and simd::lane_bits sets bit l for each true lane. Exact: they only move values.
TEST_CASE_TEMPLATE("store_records, scatter and lane_bits address lane by lane", T, float, double) {
  using B = xsimd::batch<T>;
  using I = index_of<B>;
  constexpr std::size_t W = B::size, R = 8;
  // Lane l goes to slot (5 l + 3) mod 2W: W distinct slots
  // among 2W (5 is coprime with 2W = 16, 32), out of order.
  std::array<std::size_t, W> slot;
  for (std::size_t l = 0; l < W; ++l)
    slot[l] = (5 * l + 3) % (2 * W);
  std::array<B, R> rows;
  alignas(64) T v[W];
  for (std::size_t i = 0; i < R; ++i) {
    for (std::size_t l = 0; l < W; ++l)
      v[l] = T(100 * i + l);
    rows[i] = B::load_aligned(v);
  }
  std::vector<T, xsimd::aligned_allocator<T, 64>> records(2 * W * R, T(-1));
  simd::store_records<R>([&](std::size_t l) { return records.data() + slot[l] * R; }, rows);
  std::vector<T> scattered(2 * W, T(-1));
  alignas(64) typename I::value_type at[W];
  for (std::size_t l = 0; l < W; ++l)
    at[l] = typename I::value_type(slot[l]);
  simd::scatter(scattered.data(), I::load_aligned(at), rows[1]);
  std::size_t written = 0;
  for (std::size_t s = 0; s < 2 * W; ++s) {
    const auto l = std::size_t(std::find(slot.begin(), slot.end(), s) - slot.begin());
    for (std::size_t i = 0; i < R; ++i)
      CHECK(records[s * R + i] == (l < W ? T(100 * i + l) : T(-1)));
    CHECK(scattered[s] == (l < W ? T(100 + l) : T(-1)));
    written += l < W;
  }
  CHECK(written == W);
  for (std::size_t l = 0; l < W; ++l)
    v[l] = T(l % 3 == 0 ? 1 : 0);
  std::uint32_t expected = 0;
  for (std::size_t l = 0; l < W; ++l)
    expected |= std::uint32_t(l % 3 == 0) << l;
  CHECK(simd::lane_bits(B::load_aligned(v) > B(0)) == expected);
  CHECK(simd::lane_bits(T(1) > T(0)) == 1u);
}

// Claim: side a of a run is read through a window (one load and a permute) exactly where its
// lanes lie among the W particles from the first lane's and those W are in the arrays, else
// gathered, and either way lane l reads x[a[q + l]]. Exact: the reads only move values. The
// blocks: one particle per lane pair (a window), a stride of 2 (spans 2W - 1: gathered), a first
// lane above the rest (a list's near and far parts meet: negative offsets, gathered), all lanes
// one particle (a window), a window that would run past the arrays' end (gathered), one that ends
// at it (offsets 0..W-1), offsets 0, W-1, ..., 1 out of order (a window), and a last lane at
// offset W (gathered).
TEST_CASE_TEMPLATE("side a of a run: a window where it fits, else a gather, the same values", T,
                   float, double) {
  using B = xsimd::batch<T>;
  constexpr std::size_t W = B::size, n = 4 * W;
  std::vector<T> x(n);
  for (std::size_t k = 0; k < n; ++k)
    x[k] = T(k) + T(0.5);
  Interactions<T> list;
  std::vector<bool> fits;
  const auto block = [&](auto&& a_of_lane, bool window) {
    for (std::size_t l = 0; l < W; ++l)
      list.a.push_back(simd::list_index(a_of_lane(l)));
    fits.push_back(window && simd::permutes_in_register<B>);
  };
  block([](std::size_t l) { return 3 + l / 2; }, true);
  block([](std::size_t l) { return 3 + 2 * l; }, false);
  block([](std::size_t l) { return l == 0 ? 9 : 8; }, false);
  block([](std::size_t) { return 7; }, true);
  block([](std::size_t l) { return n - 3 + l % 3; }, false);
  block([](std::size_t l) { return n - W + l; }, true);
  block([](std::size_t l) { return l == 0 ? 3 : 3 + W - l; }, true);
  block([](std::size_t l) { return l + 1 < W ? 3 + l : 3 + W; }, false);
  for (std::size_t blk = 0; blk < fits.size(); ++blk) {
    const std::size_t q = blk * W;
    detail::with_side_a(list, detail::Run<B>{q}, n, [&](const auto& a) {
      CHECK(std::is_same_v<std::decay_t<decltype(a)>, detail::Window<B>> == fits[blk]);
      alignas(64) T read[W];
      a(x).store_aligned(read);
      for (std::size_t l = 0; l < W; ++l)
        CHECK(read[l] == x[std::size_t(list.a[q + l])]);
    });
  }
}
