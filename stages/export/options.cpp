#include "stages/export/options.h"

namespace citylod {

namespace {

using X = ExportOptions;

OptionTable<X> makeTable() {
  OptionTable<X> t(Phase::Export);
  t.choice("image_format", [](X& o) -> std::string& { return o.imageFormat; }, {"jpeg", "webp"}, "webp",
           "`jpeg` (source JPEGs embedded untouched) or `webp` (`EXT_texture_webp`)");
  t.range<int>("jpeg_quality", [](X& o) -> int& { return o.jpegQuality; }, 1, 100, "", "85",
               "JPEG quality when a texture must be re-encoded");
  t.range<int>("webp_quality", [](X& o) -> int& { return o.webpQuality; }, 1, 100, "", "80", "WebP quality");
  t.flag("draco", [](X& o) -> bool& { return o.draco; }, "`KHR_draco_mesh_compression` on every primitive");
  t.range<int>("position_bits", [](X& o) -> int& { return o.dracoPositionBits; }, 8, 30, "bits", "14",
               "Draco quantization of positions (per node box)");
  t.range<int>("texcoord_bits", [](X& o) -> int& { return o.dracoTexcoordBits; }, 8, 30, "bits", "16",
               "Draco quantization of texture coordinates");
  t.range<int>("draco_speed", [](X& o) -> int& { return o.dracoSpeed; }, 0, 10, "", "7",
               "Draco encoder speed, 0 best … 10 fastest");
  t.flag("b3dm", [](X& o) -> bool& { return o.b3dm; },
         "3D Tiles 1.0 `.b3dm` contents (asset.version 1.0) for older viewers");
  t.flag("rebake_leaves", [](X& o) -> bool& { return o.rebakeLeaves; },
         "leaves re-atlased from their own textures when exported: charts grown on the leaf (`lod.charts`), "
         "baked at its own texel density, JPEG at `jpeg_quality`; drops the source atlases' padding "
         "(issue 20 item 2, measured in bench/quality/RESULTS-viewer.md)");
  return t;
}

}  // namespace

const OptionTable<ExportOptions>& exportOptionTable() {
  static const OptionTable<ExportOptions> table = makeTable();
  return table;
}

}  // namespace citylod
