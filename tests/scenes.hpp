#pragma once
// Scenes shared by the tests: random polydisperse systems in a periodic box.
#include "core/engine.hpp"
#include "models/compose.hpp"
#include "models/linear_spring.hpp"
#include <random>

namespace dem::test {

// n spheres with diameters uniform in [1, 1.5] mm placed uniformly at random (overlaps allowed)
// in a box periodic in x and y and bounded in z, sized for the asked solid fraction.
template <class T>
void random_spheres(Particles<T>& p, Box<T>& box, std::size_t n, double solid_fraction,
                    unsigned seed, double density = 2650) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> d(1e-3, 1.5e-3), u(0, 1);
  std::vector<double> r(n);
  double volume = 0;
  for (auto& ri : r)
    ri = d(rng) / 2, volume += 4.0 / 3.0 * 3.141592653589793 * ri * ri * ri;
  const double L = std::cbrt(volume / solid_fraction);
  box.lower = {T(0), T(0), T(0)};
  box.upper = {T(L), T(L), T(L)};
  box.periodic = {true, true, false};
  for (std::size_t k = 0; k < n; ++k)
    p.add(T(u(rng) * L), T(u(rng) * L), T(r[k] + u(rng) * (L - 2 * r[k])), T(r[k]), T(density));
}

// The dense scene of the integrator and far-field tests: 3000 spheres of random_spheres at a
// solid fraction of 0.45 between plane walls at z = 0 and the box's top, random velocities
// (0.05 m/s per component) and z spins (5 rad/s), dt = 2e-5 s.
template <class Engine>
void dense_start(Engine& e) {
  using T = typename Engine::real;
  random_spheres(e.particles, e.box, 3000, 0.45, 5);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0, 0.05);
  for (std::size_t k = 0; k < e.particles.size(); ++k) {
    e.particles.vx[k] = T(g(rng)), e.particles.vy[k] = T(g(rng)), e.particles.vz[k] = T(g(rng));
    e.particles.wz[k] = T(100 * g(rng));
  }
  e.planes = {Plane<T>{{0, 0, 0}, {0, 0, 1}, 0}, Plane<T>{{0, 0, e.box.upper[2]}, {0, 0, -1}, 0}};
  e.dt = T(2e-5);
}

// Frictional, damped linear springs, soft enough for random_spheres' overlaps.
template <class T>
LinearSpring<T> dense_springs() {
  return {.k_n = T(200), .gamma_n = T(0.002), .k_t = T(150), .friction = T(0.5)};
}
// The same springs with Pitois lubrication out to a gap of 0.4 mm (a third of <d>): most entries
// of the list are in range but out of contact, as in a lubricated shear cell.
template <class T>
Compose<LinearSpring<T>, PitoisLubrication<T>> dense_lubricated() {
  PitoisLubrication<T> lub{.viscosity = T(0.01), .gap_min = T(2e-5), .gap_max = T(4e-4)};
  lub.validate();
  return Compose<LinearSpring<T>, PitoisLubrication<T>>(dense_springs<T>(), lub);
}

} // namespace dem::test
