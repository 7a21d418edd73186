// CIELAB (D65) conversions of sRGB values and the CIEDE2000 colour difference.
#pragma once

#include <array>

namespace citylod::colour {

/// sRGB components in 0..1 to CIELAB (D65 white, L* 0..100).
std::array<float, 3> srgbToLab(float r, float g, float b);
/// A grey sRGB value in 0..1 to L* (a* = b* = 0).
float greyToL(float v);
/// CIELAB to sRGB components in 0..1 (clamped).
std::array<float, 3> labToSrgb(const std::array<float, 3>& lab);
/// L* to a grey sRGB value in 0..1 (clamped).
float lToGrey(float L);

/// CIEDE2000 colour difference (Sharma, Wu, Dalal 2005; kL = kC = kH = 1).
double ciede2000(const std::array<float, 3>& lab1, const std::array<float, 3>& lab2);

}  // namespace citylod::colour
