// Bad input stops before any step runs, with a message naming the particle and the value.
#include "models/linear_spring.hpp"
#include "scenes.hpp"
#include <doctest/doctest.h>

using namespace dem;

namespace {
template <class T>
Engine<T, LinearSpring<T>> small_scene() {
  Engine<T, LinearSpring<T>> e(LinearSpring<T>{});
  e.box.lower = {0, 0, 0};
  e.box.upper = {T(0.02), T(0.02), T(0.02)};
  e.particles.add(T(0.005), T(0.005), T(0.005), T(5e-4), T(2650));
  e.particles.add(T(0.010), T(0.005), T(0.005), T(5e-4), T(2650));
  e.dt = T(1e-6);
  return e;
}
template <class F>
std::string message_of(F&& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "no error";
}
} // namespace

TEST_CASE_TEMPLATE("bad input is refused before any step, naming particle and value", T, float,
                   double) {
  {
    auto e = small_scene<T>();
    e.particles.z[1] = T(0.03);
    const auto m = message_of([&] { e.setup(); });
    CHECK(m.find("particle 1") != std::string::npos);
    CHECK(m.find("outside the box") != std::string::npos);
    CHECK(e.step_count == 0);
  }
  {
    auto e = small_scene<T>();
    e.particles.radius[0] = T(-1e-4);
    const auto m = message_of([&] { e.setup(); });
    CHECK(m.find("particle 0: radius = -0.0001") != std::string::npos);
  }
  {
    auto e = small_scene<T>();
    e.particles.vy[1] = std::numeric_limits<T>::quiet_NaN();
    const auto m = message_of([&] { e.setup(); });
    CHECK(m.find("particle 1: vy = nan") != std::string::npos);
  }
  {
    auto e = small_scene<T>();
    e.box.upper[0] = T(0.003); // range = 2 R + skin = 1.2 mm: 0.3 cm holds 2 cells, 0.2 does not
    e.particles.x = {T(0.001), T(0.002)};
    CHECK(message_of([&] { e.setup(); }) == "no error");
    auto f = small_scene<T>();
    f.box.upper[0] = T(0.002);
    f.particles.x = {T(0.0005), T(0.0015)};
    const auto m = message_of([&] { f.setup(); });
    CHECK(m.find("smaller than two cells") != std::string::npos);
  }
}
