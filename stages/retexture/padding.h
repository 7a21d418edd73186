// Atlas padding fill of a textured mesh's own textures (`ingest.fill_padding`).
//
// ContextCapture's leaf atlases are three quarters padding: thousands of charts of ~5 faces with
// black texels between them. A viewer samples them through mip levels, and from the second
// level on a chart's texels average with that black: distant surfaces darken and chart
// borders show as dark lines (what one sample per pixel, as every viewer draws, makes of chart
// soup). Filling the padding by pull-push from the charts (retex::pushPull, the fill of the
// rebuilt atlases) leaves every texel a face reads as it was and gives the mip levels the
// charts' own colours. The UVs and the geometry do not change.
#pragma once

#include <cstddef>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"

namespace citylod::retex {

struct PaddingFillStats {
  std::size_t texturesFilled = 0;  ///< re-encoded textures
  std::size_t texelsFilled = 0;    ///< padding texels replaced
  std::size_t bytesBefore = 0, bytesAfter = 0;  ///< encoded bytes of the textures, before and after
  /// Every texture's padding holds the fill now (re-encoded, or it had none, or no face uses it);
  /// false where one kept its bytes with padding (alpha, another format, a failure).
  bool complete = false;
};

/// Replaces the padding texels (centres farther than 0.3 texel from every face using the texture) of
/// every texture of `mesh` by the pull-push fill of the charts, and re-encodes the texture:
/// JPEG at `jpegQuality` (grey stays grey), PNG stays PNG. A texture without padding, one that
/// no face uses, or one with alpha keeps its bytes. Decoding failures are errors in `diagnostics`.
PaddingFillStats fillAtlasPadding(Mesh& mesh, int jpegQuality, Diagnostics& diagnostics);

}  // namespace citylod::retex
