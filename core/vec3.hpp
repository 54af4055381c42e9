#pragma once
// A 3-vector over any arithmetic value type: a scalar or a SIMD batch (one kernel, two paths).
#include "core/simd.hpp"

namespace dem {

template <class B>
struct Vec3 {
  B x, y, z;
  Vec3() = default;
  Vec3(B x_, B y_, B z_) : x(x_), y(y_), z(z_) {}
  static Vec3 zero() { return {B(0), B(0), B(0)}; }
  Vec3& operator+=(const Vec3& o) {
    x += o.x;
    y += o.y;
    z += o.z;
    return *this;
  }
  Vec3& operator-=(const Vec3& o) {
    x -= o.x;
    y -= o.y;
    z -= o.z;
    return *this;
  }
  friend Vec3 operator+(Vec3 a, const Vec3& b) { return a += b; }
  friend Vec3 operator-(Vec3 a, const Vec3& b) { return a -= b; }
  friend Vec3 operator-(const Vec3& a) { return {-a.x, -a.y, -a.z}; }
  friend Vec3 operator*(const B& s, const Vec3& a) { return {s * a.x, s * a.y, s * a.z}; }
  friend Vec3 operator*(const Vec3& a, const B& s) { return s * a; }
};

template <class B>
inline B dot(const Vec3<B>& a, const Vec3<B>& b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
template <class B>
inline Vec3<B> cross(const Vec3<B>& a, const Vec3<B>& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <class B>
inline B norm2(const Vec3<B>& a) {
  return dot(a, a);
}
template <class B, class M>
inline Vec3<B> select(const M& mask, const Vec3<B>& a, const Vec3<B>& b) {
  return {simd::select(mask, a.x, b.x), simd::select(mask, a.y, b.y), simd::select(mask, a.z, b.z)};
}

} // namespace dem
