// `citylod perturb INPUT OUT [--seed S]`: the known-answer input of issue 5's balancing test.
//
// Every tile's textures get a colour perturbation drawn from a fixed seed and the tile's name
// (so it does not depend on tile order): per channel c and 8-bit value v in [0, 1],
//   v' = clamp(gain * wb[c] * v^gamma),  gain in [gainMin, gainMax], gamma in [gammaMin, gammaMax],
//   wb = (1 + w_r, 1, 1 + w_b) with w_r, w_b in [-whiteBalance, whiteBalance]  (a white-balance shift).
// The copy is written as an OBJ tile folder that the OBJ reader reads back to the same meshes
// (positions %.17g, uvs %.9g: bit-exact round trips), with the input's metadata.xml copied, so
// tile names, keys and georeferencing are those of the input:
//   OUT/metadata.xml, OUT/Data/<tile>/<tile>.obj + .mtl + <tile>_<i>.jpg, OUT/perturbation.json.
#pragma once

#include <array>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"

namespace citylod::perturb {

struct PerturbOptions {
  std::uint64_t seed = 5;
  double gainMin = 0.75, gainMax = 1.25;
  double gammaMin = 0.8, gammaMax = 1.25;
  double whiteBalance = 0.08;  ///< largest relative change of the red and blue channels
  int jpegQuality = 95;        ///< of the written textures
};

struct TilePerturbation {
  double gain = 1, gamma = 1;
  std::array<double, 3> wb{1, 1, 1};  ///< R, G, B multipliers
  nlohmann::json toJson() const;
};

/// The perturbation of the tile named `tileName` (deterministic in seed and name).
TilePerturbation perturbationFor(const std::string& tileName, const PerturbOptions& options);

/// The texture with the perturbation applied, re-encoded (JPEG at `jpegQuality`, PNG stays PNG).
/// Grey textures get the mean of the three white-balance factors. Unchanged on decode failure (false).
bool perturbTexture(Texture& texture, const TilePerturbation& p, int jpegQuality);

/// Writes `mesh` as an OBJ tile (`dir`/`name`.obj, .mtl, `name`_<i>.<jpg|png>). False and a
/// diagnostic on I/O failure.
bool writeObjTile(const Mesh& mesh, const std::string& dir, const std::string& name, Diagnostics& diagnostics);

/// Reads every tile of `input` (any format planInput reads), perturbs it and writes the copy to
/// `outDir`. Returns the manifest {seed, options, tiles: {name: perturbation}}; errors in `diagnostics`.
nlohmann::json writePerturbedCopy(const std::string& input, const std::string& outDir, const PerturbOptions& options,
                                  Diagnostics& diagnostics);

}  // namespace citylod::perturb
