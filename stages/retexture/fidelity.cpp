// Texture fidelity on surface samples: candidate colour (its own texture) against the
// reference colour at the closest reference point; PSNR over RGB with an 8-bit peak.
// Sample i's position is a fixed function of (seed, i): area-uniform face choice, uniform
// barycentrics (Turk 1990 square-root rule).
#include <algorithm>
#include <cmath>
#include <limits>

#include <tbb/parallel_for.h>

#include "stages/retexture/retexture.h"
#include "stages/retexture/surface_query.h"

namespace citylod {

namespace {
std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
double unit(std::uint64_t x) { return double(x >> 11) * (1.0 / 9007199254740992.0); }
}  // namespace

FidelityResult measureTextureFidelity(const Mesh& candidate, const Mesh& reference, const FidelityOptions& options) {
  FidelityResult r;
  const std::size_t nf = candidate.triangleCount();
  if (nf == 0 || reference.triangleCount() == 0) {
    r.diagnostics.error("", "fidelity: empty mesh");
    return r;
  }
  retex::TextureSampler cand(candidate, r.diagnostics), ref(reference, r.diagnostics);
  if (r.diagnostics.hasErrors()) return r;
  retex::SurfaceIndex index(reference);
  std::vector<double> cum(nf + 1, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    const auto* I = &candidate.indices[3 * f];
    const double* a = &candidate.positions[3 * I[0]];
    const double* b = &candidate.positions[3 * I[1]];
    const double* c = &candidate.positions[3 * I[2]];
    const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    const double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    cum[f + 1] = cum[f] + 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  }
  const std::size_t ns = options.samples;
  std::vector<double> se(ns, -1), ae(ns, 0), dist(ns, 0);
  tbb::parallel_for(std::size_t(0), ns, [&](std::size_t i) {
    const std::uint64_t h = splitmix(options.seed * 0x100000001B3ull + i);
    const double target = unit(h) * cum[nf];
    std::size_t f = std::size_t(std::upper_bound(cum.begin(), cum.end(), target) - cum.begin());
    f = std::min(nf - 1, f == 0 ? 0 : f - 1);
    const double r1 = std::sqrt(unit(splitmix(h))), r2 = unit(splitmix(h ^ 0xABCDEF));
    const double b1 = r1 * (1 - r2), b2 = r1 * r2;
    std::array<float, 3> cc{}, rc{};
    if (!cand.sample(std::uint32_t(f), b1, b2, cc)) return;
    const auto* I = &candidate.indices[3 * f];
    std::array<double, 3> p{};
    for (int k = 0; k < 3; ++k)
      p[std::size_t(k)] = (1 - b1 - b2) * candidate.positions[3 * I[0] + std::size_t(k)] +
                          b1 * candidate.positions[3 * I[1] + std::size_t(k)] + b2 * candidate.positions[3 * I[2] + std::size_t(k)];
    retex::SurfaceHit hit = index.closest(p, options.nearRadius);
    if (!hit.found()) hit = index.closest(p, std::numeric_limits<double>::infinity());
    if (!hit.found() || !ref.sample(hit.face, hit.b1, hit.b2, rc)) return;
    double s = 0, a = 0;
    for (int k = 0; k < 3; ++k) {
      const double d = double(cc[std::size_t(k)]) - double(rc[std::size_t(k)]);
      s += d * d;
      a += std::abs(d);
    }
    se[i] = s / 3;
    ae[i] = a / 3;
    dist[i] = hit.distance;
  });
  double sum = 0, sumA = 0, sumD = 0;
  for (std::size_t i = 0; i < ns; ++i)
    if (se[i] >= 0) {
      ++r.samples;
      sum += se[i];
      sumA += ae[i];
      sumD += dist[i];
    }
  if (r.samples == 0) {
    r.diagnostics.error("", "fidelity: no textured samples");
    return r;
  }
  const double mse = sum / double(r.samples);
  r.rmse = std::sqrt(mse);
  r.meanAbs = sumA / double(r.samples);
  r.meanDistance = sumD / double(r.samples);
  r.psnr = mse > 0 ? 10 * std::log10(255.0 * 255.0 / mse) : std::numeric_limits<double>::infinity();
  return r;
}

}  // namespace citylod
