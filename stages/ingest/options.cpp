#include "stages/ingest/options.h"

namespace citylod {

namespace {

using I = IngestOptions;

OptionTable<I> makeTable() {
  OptionTable<I> t(Phase::Ingest);
  t.choice("format", [](I& o) -> std::string& { return o.format; }, {"auto", "osgb", "obj", "ply", "3dtiles"}, "",
           "the input's format; `auto` tells it from the input path");
  t.range<std::uint32_t>("max_texture_size", [](I& o) -> std::uint32_t& { return o.maxTextureSize; }, 16, 1u << 20,
                         "pixels", "4096", "textures larger than this (pixels per side) fail their tile");
  t.choice("double_sided", [](I& o) -> std::string& { return o.doubleSided; }, {"auto", "true", "false"}, "false",
           "materials drawn double-sided (glTF `doubleSided`): `auto` = as the source's viewer draws them (OSGB: both "
           "sides unless a `CullFace` is on in the state sets above a geometry — ContextCapture sets none and winds "
           "parts of its façades inwards, so culled back faces make whole façades vanish; glTF / 3D Tiles input: the "
           "materials' own `doubleSided`; OBJ and PLY say nothing: both sides), `true` / `false` = every tile. The "
           "geometry's winding is never changed (but for OSG `CullFace FRONT`, whose visible side is the back)");
  t.flag("fill_padding", [](I& o) -> bool& { return o.fillPadding; },
         "fill the padding between the charts of every input tile's textures (pull-push from the charts, "
         "`stages/retexture/padding.h`) and re-encode them at `ingest.jpeg_quality`: a viewer's mip levels then keep "
         "the charts' colours instead of averaging them with the producer's black padding (ContextCapture's leaf "
         "atlases are ~¾ padding). UVs and geometry unchanged");
  t.range<int>("jpeg_quality", [](I& o) -> int& { return o.jpegQuality; }, 1, 100, "", "85",
               "JPEG quality of the textures ingest re-encodes (`fill_padding`)");
  t.choice("recut", [](I& o) -> std::string& { return o.recut; }, {"auto", "on", "off"}, "on",
           "re-cut the leaves into the quadtree's cells before the LOD build (`stages/recut/README.md`): every leaf "
           "cut at the cell sides, each cell's pieces of every leaf merged into one leaf, so the locked borders are "
           "the cells' sides; `auto` = when the leaves do not line up with the cells (a leaf off the leaf level, "
           "crossing its cell's sides or overlapping another by more than `lod.border_tolerance`: rotated, offset or "
           "irregular tilings, other tilers' 3D Tiles; ContextCapture's grids overrun by ~0.17 m and are not re-cut)");
  return t;
}

using G = GeorefOptions;

OptionTable<G> makeGeorefTable() {
  OptionTable<G> t(Phase::Ingest);
  t.scalar<std::string>("srs", [](G& o) -> std::string& { return o.srs; }, nullptr, "", "", "EPSG:4547",
                        "the input's SRS: `EPSG:n`, a WKT, or the path of a file holding one (CLI `--srs`). With "
                        "`metadata.xml` it replaces the file's `<SRS>` (its `<SRSOrigin>` stays); without, the input's "
                        "coordinates are absolute in this SRS (the frame's origin: `georef.origin`, else the centre of "
                        "the tiles). An OSGB production without `metadata.xml` needs `georef.srs` or `georef.origin`");
  t.custom(
      "origin", "LAT,LON,H (a string or a list of 2 or 3 numbers)", "", "degrees, degrees, metres",
      "22.49514,113.37999,0",
      "WGS84 latitude, longitude and height (on `georef.vertical`) of the input's (0, 0, 0): the frame is ENU there "
      "(CLI `--origin`); replaces `metadata.xml`'s origin",
      [](G& o, const OptionValue& v) {
        std::string text;
        for (const auto& item : v.items) text += (text.empty() ? "" : ",") + item;
        if (text.empty()) {
          o.origin.reset();
          return;
        }
        std::array<double, 3> lla{};
        if (!parseOriginLatLonH(text, lla))
          throw OptionValueError("expected LAT,LON,H (WGS84 degrees, metres), got '" + text + "'");
        o.origin = lla;
      },
      [](const G& o) {
        if (!o.origin) return OptionValue::scalar("");
        const auto& a = *o.origin;
        return OptionValue::scalar(options_detail::numberText(a[0]) + "," + options_detail::numberText(a[1]) + "," +
                                   options_detail::numberText(a[2]));
      });
  t.range<double>("height_offset", [](G& o) -> double& { return o.heightOffset; }, -1e5, 1e5, "metres", "10",
                  "metres added to every height: the root transform moves along the origin's up axis (CLI "
                  "`--height-offset`)");
  t.choice("vertical", [](G& o) -> std::string& { return o.vertical; }, {"ellipsoidal", "egm96"}, "egm96",
           "the datum of the input's heights: `ellipsoidal` (WGS84, as 3D Tiles wants) or `egm96` (orthometric: the "
           "EGM96 geoid undulation at the origin is added, PROJ with Debian's `proj-data` grid `egm96_15.gtx`; "
           "production5: -5.37 m) (CLI `--vertical`); `report.json` `georeference` says what was applied");
  return t;
}

}  // namespace

const OptionTable<GeorefOptions>& georefOptionTable() {
  static const OptionTable<GeorefOptions> table = makeGeorefTable();
  return table;
}

const OptionTable<IngestOptions>& ingestOptionTable() {
  static const OptionTable<IngestOptions> table = makeTable();
  return table;
}

}  // namespace citylod
