// Integers in glTF and 3D Tiles JSON, the way JSON Schema defines them.
//
// The glTF 2.0 and 3D Tiles schemas type indices, offsets, lengths, counts and enums as
// "integer", and JSON Schema's "integer" is any number whose fractional part is zero: 0.0,
// 3.0 and 1e2 are integers. Some producers (CesiumLab among them) write every number as a
// float ("texCoord":0.0, "index":0.0); the Khronos validator accepts that and viewers read it.
// This is the one place the readers take such a field: it tells an integer written as an
// integer from an integral float (so the caller can warn about the producer once) from a
// number that is no integer (0.5) or is out of range (-1, 1e30), which stay errors.
// Header-only; users link nlohmann_json themselves (as the 3D Tiles reader and check do).
#pragma once

#include <cmath>
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

namespace citylod::gltf {

enum class IntegerForm {
  Integer,        ///< a JSON integer in range
  IntegralFloat,  ///< a JSON float with zero fraction (0.0, 3.0, 1e2) in range: tolerated
  NotAnInteger,   ///< not a number, or a number with a fraction (0.5), or not finite
  OutOfRange,     ///< an integral number below 0 or above the field's maximum
};

/// Largest integer a double holds exactly (2^53): integral floats beyond are out of range.
inline constexpr double kMaxExactDouble = 9007199254740992.0;

/// Reads `v` as an integer in [0, max] into `out` (set only for Integer and IntegralFloat).
inline IntegerForm readUnsignedInteger(const nlohmann::json& v, std::uint64_t max, std::uint64_t& out) {
  if (v.is_number_unsigned()) {
    const auto u = v.get<std::uint64_t>();
    if (u > max) return IntegerForm::OutOfRange;
    out = u;
    return IntegerForm::Integer;
  }
  if (v.is_number_integer()) return IntegerForm::OutOfRange;  // a negative integer
  if (!v.is_number_float()) return IntegerForm::NotAnInteger;
  const double d = v.get<double>();
  if (!std::isfinite(d) || d != std::floor(d)) return IntegerForm::NotAnInteger;
  if (d < 0 || d > kMaxExactDouble || d > static_cast<double>(max)) return IntegerForm::OutOfRange;
  out = static_cast<std::uint64_t>(d);  // -0.0 is 0
  return IntegerForm::IntegralFloat;
}

/// The error text for a field that is not an acceptable integer: `what` names the field
/// ("material 0 baseColorTexture 'texCoord'"), the value is shown as written.
inline std::string integerError(const std::string& what, const nlohmann::json& v, IntegerForm form, std::uint64_t max) {
  const std::string shown = v.dump();
  if (form == IntegerForm::OutOfRange)
    return what + " is " + shown + ", out of range (0 to " + std::to_string(max) + ")";
  return what + " is " + shown + ", not an integer";
}

}  // namespace citylod::gltf
