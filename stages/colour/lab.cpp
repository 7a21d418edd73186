// CIELAB / CIEDE2000. Formulas: IEC 61966-2-1 (sRGB), CIE 15:2004 (Lab), and
// G. Sharma, W. Wu, E. N. Dalal, "The CIEDE2000 color-difference formula: implementation notes,
// supplementary test data, and mathematical observations", Color Res. Appl. 30(1), 2005.
#include "stages/colour/lab.h"

#include <algorithm>
#include <cmath>

namespace citylod::colour {
namespace {

constexpr double kXn = 0.95047, kYn = 1.0, kZn = 1.08883;

double toLinear(double v) { return v <= 0.04045 ? v / 12.92 : std::pow((v + 0.055) / 1.055, 2.4); }
double toGamma(double v) { return v <= 0.0031308 ? 12.92 * v : 1.055 * std::pow(v, 1.0 / 2.4) - 0.055; }
double f(double t) { return t > 216.0 / 24389.0 ? std::cbrt(t) : (24389.0 / 27.0 * t + 16.0) / 116.0; }
double fInv(double t) { return t * t * t > 216.0 / 24389.0 ? t * t * t : (116.0 * t - 16.0) * 27.0 / 24389.0; }
float clamp01(double v) { return float(std::clamp(v, 0.0, 1.0)); }

}  // namespace

std::array<float, 3> srgbToLab(float r8, float g8, float b8) {
  const double r = toLinear(r8), g = toLinear(g8), b = toLinear(b8);
  const double x = (0.4124564 * r + 0.3575761 * g + 0.1804375 * b) / kXn;
  const double y = (0.2126729 * r + 0.7151522 * g + 0.0721750 * b) / kYn;
  const double z = (0.0193339 * r + 0.1191920 * g + 0.9503041 * b) / kZn;
  const double fx = f(x), fy = f(y), fz = f(z);
  return {float(116.0 * fy - 16.0), float(500.0 * (fx - fy)), float(200.0 * (fy - fz))};
}

float greyToL(float v) { return float(116.0 * f(toLinear(v)) - 16.0); }

std::array<float, 3> labToSrgb(const std::array<float, 3>& lab) {
  const double fy = (lab[0] + 16.0) / 116.0;
  const double fx = fy + lab[1] / 500.0, fz = fy - lab[2] / 200.0;
  const double x = fInv(fx) * kXn, y = fInv(fy) * kYn, z = fInv(fz) * kZn;
  const double r = 3.2404542 * x - 1.5371385 * y - 0.4985314 * z;
  const double g = -0.9692660 * x + 1.8760108 * y + 0.0415560 * z;
  const double b = 0.0556434 * x - 0.2040259 * y + 1.0572252 * z;
  return {clamp01(toGamma(std::max(r, 0.0))), clamp01(toGamma(std::max(g, 0.0))), clamp01(toGamma(std::max(b, 0.0)))};
}

float lToGrey(float L) { return clamp01(toGamma(std::max(fInv((L + 16.0) / 116.0), 0.0))); }

double ciede2000(const std::array<float, 3>& lab1, const std::array<float, 3>& lab2) {
  constexpr double kPi = 3.14159265358979323846;
  const double L1 = lab1[0], a1 = lab1[1], b1 = lab1[2];
  const double L2 = lab2[0], a2 = lab2[1], b2 = lab2[2];
  const double C1 = std::hypot(a1, b1), C2 = std::hypot(a2, b2);
  const double Cm = 0.5 * (C1 + C2);
  const double Cm7 = std::pow(Cm, 7.0);
  const double G = 0.5 * (1.0 - std::sqrt(Cm7 / (Cm7 + 6103515625.0)));  // 25^7
  const double a1p = (1.0 + G) * a1, a2p = (1.0 + G) * a2;
  const double C1p = std::hypot(a1p, b1), C2p = std::hypot(a2p, b2);
  auto hue = [&](double b, double ap) {
    if (b == 0 && ap == 0) return 0.0;
    double h = std::atan2(b, ap) * 180.0 / kPi;
    return h < 0 ? h + 360.0 : h;
  };
  const double h1p = hue(b1, a1p), h2p = hue(b2, a2p);
  const double dLp = L2 - L1, dCp = C2p - C1p;
  double dhp = 0;
  if (C1p * C2p != 0) {
    dhp = h2p - h1p;
    if (dhp > 180) dhp -= 360;
    else if (dhp < -180) dhp += 360;
  }
  const double dHp = 2.0 * std::sqrt(C1p * C2p) * std::sin(dhp * kPi / 360.0);
  const double Lmp = 0.5 * (L1 + L2), Cmp = 0.5 * (C1p + C2p);
  double hmp = h1p + h2p;
  if (C1p * C2p != 0) {
    if (std::abs(h1p - h2p) <= 180) hmp *= 0.5;
    else if (h1p + h2p < 360) hmp = 0.5 * (hmp + 360);
    else hmp = 0.5 * (hmp - 360);
  }
  const double deg = kPi / 180.0;
  const double T = 1 - 0.17 * std::cos((hmp - 30) * deg) + 0.24 * std::cos(2 * hmp * deg) +
                   0.32 * std::cos((3 * hmp + 6) * deg) - 0.20 * std::cos((4 * hmp - 63) * deg);
  const double dTheta = 30.0 * std::exp(-((hmp - 275) / 25) * ((hmp - 275) / 25));
  const double Cmp7 = std::pow(Cmp, 7.0);
  const double RC = 2.0 * std::sqrt(Cmp7 / (Cmp7 + 6103515625.0));
  const double Lm50 = (Lmp - 50) * (Lmp - 50);
  const double SL = 1 + 0.015 * Lm50 / std::sqrt(20 + Lm50);
  const double SC = 1 + 0.045 * Cmp, SH = 1 + 0.015 * Cmp * T;
  const double RT = -std::sin(2 * dTheta * deg) * RC;
  const double tL = dLp / SL, tC = dCp / SC, tH = dHp / SH;
  return std::sqrt(tL * tL + tC * tC + tH * tH + RT * tC * tH);
}

}  // namespace citylod::colour
