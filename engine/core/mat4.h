// Column-major 4x4 double matrices as 3D Tiles and glTF write them (element [c*4+r]); shared by
// the georeferencing, the 3D Tiles reader and the tileset checker.
#pragma once

#include <array>
#include <cmath>

namespace citylod {

using Mat4 = std::array<double, 16>;

inline constexpr Mat4 kIdentity{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};

/// glTF is Y-up, 3D Tiles Z-up: (x, y, z)_gltf -> (x, -z, y). The 3D Tiles spec's
/// y-up-to-z-up matrix (a +90 degree rotation about X).
inline constexpr Mat4 kYUpToZUp{1, 0, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 1};

inline Mat4 mul(const Mat4& a, const Mat4& b) {
  Mat4 r{};
  for (int c = 0; c < 4; ++c)
    for (int rr = 0; rr < 4; ++rr) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += a[k * 4 + rr] * b[c * 4 + k];
      r[c * 4 + rr] = s;
    }
  return r;
}

inline Mat4 translation(double x, double y, double z) {
  Mat4 m = kIdentity;
  m[12] = x;
  m[13] = y;
  m[14] = z;
  return m;
}

/// p' = M p for a point (w = 1).
inline std::array<double, 3> transformPoint(const Mat4& m, const std::array<double, 3>& p) {
  return {m[0] * p[0] + m[4] * p[1] + m[8] * p[2] + m[12], m[1] * p[0] + m[5] * p[1] + m[9] * p[2] + m[13],
          m[2] * p[0] + m[6] * p[1] + m[10] * p[2] + m[14]};
}
inline std::array<double, 3> transformVector(const Mat4& m, const std::array<double, 3>& v) {
  return {m[0] * v[0] + m[4] * v[1] + m[8] * v[2], m[1] * v[0] + m[5] * v[1] + m[9] * v[2],
          m[2] * v[0] + m[6] * v[1] + m[10] * v[2]};
}

/// p' = M p for a point (w = 1).
inline std::array<double, 3> transformPoint(const Mat4& m, const double* p) {
  return {m[0] * p[0] + m[4] * p[1] + m[8] * p[2] + m[12], m[1] * p[0] + m[5] * p[1] + m[9] * p[2] + m[13],
          m[2] * p[0] + m[6] * p[1] + m[10] * p[2] + m[14]};
}

/// v' = M v for a direction (w = 0).
inline std::array<double, 3> transformVector(const Mat4& m, const double* v) {
  return {m[0] * v[0] + m[4] * v[1] + m[8] * v[2], m[1] * v[0] + m[5] * v[1] + m[9] * v[2],
          m[2] * v[0] + m[6] * v[1] + m[10] * v[2]};
}

/// Determinant of the upper-left 3x3 (negative: the transform mirrors, winding flips).
inline double det3(const Mat4& m) {
  return m[0] * (m[5] * m[10] - m[9] * m[6]) - m[4] * (m[1] * m[10] - m[9] * m[2]) +
         m[8] * (m[1] * m[6] - m[5] * m[2]);
}

/// Inverse of a rigid transform (orthonormal rotation + translation).
inline Mat4 rigidInverse(const Mat4& m) {
  Mat4 r = kIdentity;
  for (int c = 0; c < 3; ++c)
    for (int rr = 0; rr < 3; ++rr) r[c * 4 + rr] = m[rr * 4 + c];
  for (int rr = 0; rr < 3; ++rr) r[12 + rr] = -(r[rr] * m[12] + r[4 + rr] * m[13] + r[8 + rr] * m[14]);
  return r;
}

inline bool allFinite(const Mat4& m) {
  for (double v : m)
    if (!std::isfinite(v)) return false;
  return true;
}

}  // namespace citylod
