#include "stages/ingest/ingest.h"
#include "stages/retexture/padding.h"

#include <cctype>
#include <cmath>
#include <filesystem>

#include "stages/ingest/mesh_repair.h"
#include "stages/ingest/metadata_xml.h"
#include "stages/ingest/obj/obj_reader.h"
#include "stages/ingest/osgb/osgb_reader.h"
#include "stages/ingest/ply/ply_reader.h"
#include "stages/ingest/tiles3d/tiles3d_reader.h"

namespace fs = std::filesystem;

namespace citylod {

namespace {
bool isExt(const fs::path& p, const char* lower) {
  std::string ext = p.extension().string();
  for (auto& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  return ext == lower;
}

std::string detectFormat(const fs::path& p) {
  std::error_code ec;
  if (fs::is_regular_file(p, ec)) {
    if (isExt(p, ".ply")) return "ply";
    if (isExt(p, ".json")) return "3dtiles";
    if (isExt(p, ".obj")) return "obj";
    if (isExt(p, ".osgb")) return "osgb";
    return {};
  }
  if (!fs::is_directory(p, ec)) return {};
  if (fs::exists(p / "tileset.json")) return "3dtiles";
  // The tile folders (any name: OSGB; Tile_*: OBJ) inside Data/ or directly in the folder, then
  // a flat folder of .osgb files.
  for (const auto& base : {p / "Data", p}) {
    if (!fs::is_directory(base, ec)) continue;
    for (const auto& d : fs::directory_iterator(base, ec)) {
      if (!d.is_directory(ec)) continue;
      const bool tileName = d.path().filename().string().rfind("Tile_", 0) == 0;
      for (const auto& f : fs::directory_iterator(d.path(), ec)) {
        if (isExt(f.path(), ".osgb")) return "osgb";
        if (tileName && isExt(f.path(), ".obj")) return "obj";
      }
    }
    for (const auto& f : fs::directory_iterator(base, ec))
      if (isExt(f.path(), ".osgb")) return "osgb";
  }
  for (const auto& f : fs::directory_iterator(p, ec))
    if (isExt(f.path(), ".ply")) return "ply";
  return {};
}

/// options.georef on a planned input (rule in ingest.h, planInput).
void finishGeoreference(IngestPlan& plan, const IngestOptions& options) {
  const GeorefOptions& go = options.georef;
  if (plan.georef.valid && plan.georef.source.empty()) plan.georef.source = plan.format == "3dtiles" ? "tileset" : plan.format;
  const std::string where = plan.metadataFile.empty() ? plan.root : plan.metadataFile;
  if (go.givesPlacement()) {
    const bool own = plan.georef.valid;
    ProductionMetadata md;
    const bool haveMd = !plan.metadataFile.empty() && parseMetadataXml(plan.metadataFile, md, plan.diagnostics);
    std::array<double, 3> centre{0, 0, 0};
    if (!haveMd && !go.origin) {
      // Coordinates in the SRS itself: the frame's origin is the centre of the quadtree's root
      // square (to the metre), subtracted from every position by readTile.
      const double h = plan.frame.rootSize / 2;
      centre = {std::round(plan.frame.originX + h), std::round(plan.frame.originY + h), 0};
    }
    Georeference g = georeferenceFromOptions(go, haveMd ? &md : nullptr, centre, where, plan.diagnostics);
    if (!g.valid) return;
    if (own)
      plan.diagnostics.warning(where, std::string("the input's own georeference (") + plan.georef.source +
                                          ") is replaced by --srs / --origin (georef.srs / georef.origin)");
    if (centre[0] != 0 || centre[1] != 0) {
      plan.datasetShift = centre;
      plan.frame.originX -= centre[0];
      plan.frame.originY -= centre[1];
      plan.diagnostics.info(where, "coordinates in the SRS: the dataset frame's origin is (" +
                                       std::to_string(centre[0]) + ", " + std::to_string(centre[1]) + ")");
    }
    plan.georef = g;
  } else if (plan.format == "osgb" && !plan.georef.valid) {
    plan.diagnostics.error(plan.root,
                           "no metadata.xml: the production has no georeference. Give it with --srs <EPSG:n|WKT file> "
                           "and/or --origin LAT,LON,H (the input's (0,0,0): WGS84 latitude, longitude, height), or "
                           "the config keys georef.srs / georef.origin");
    return;
  }
  applyHeightOptions(plan.georef, go, where, plan.diagnostics);
}
}  // namespace

IngestPlan planInput(const std::string& inputPath, const IngestOptions& options) {
  std::string format = options.format;
  if (format == "auto") format = detectFormat(inputPath);
  IngestPlan plan;
  if (format == "osgb") {
    plan = planOsgb(inputPath, options);
  } else if (format == "obj") {
    plan = planObj(inputPath, options);
  } else if (format == "ply") {
    plan = planPly(inputPath, options);
  } else if (format == "3dtiles") {
    plan = planTiles3d(inputPath, options);
  } else {
    plan.root = inputPath;
    plan.diagnostics.error(inputPath, format.empty()
                                          ? "cannot tell the input format; expected one of: " + std::string(kInputLayouts)
                                          : "unknown input format '" + format + "'");
    return plan;
  }
  plan.format = format;
  if (!plan.diagnostics.hasErrors()) {
    finishGeoreference(plan, options);
    // No usable georeference stops the run before any tile is read (the output would be misplaced).
    if (plan.diagnostics.hasErrors()) plan.sources.clear();
  }
  return plan;
}

IngestResult readTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options) {
  IngestResult r;
  try {
    if (source.format == "osgb") r = readOsgbTile(source, plan, options);
    else if (source.format == "obj") r = readObjTile(source, plan, options);
    else if (source.format == "ply") r = readPlyTile(source, plan, options);
    else if (source.format == "3dtiles") r = readTiles3dTile(source, plan, options);
    else r.diagnostics.error(source.name, "unknown source format '" + source.format + "'");
  } catch (const std::exception& e) {
    r = IngestResult{};
    r.diagnostics.error(source.files.empty() ? source.name : source.files.front(),
                        std::string("reader failed: ") + e.what());
  }
  const std::string file = source.files.empty() ? source.name : source.files.front();
  if (plan.datasetShift != std::array<double, 3>{0, 0, 0})
    for (std::size_t i = 0; i < r.mesh.positions.size(); ++i) r.mesh.positions[i] -= plan.datasetShift[i % 3];
  if (options.doubleSided == "true") r.mesh.doubleSided = true;
  else if (options.doubleSided == "false") r.mesh.doubleSided = false;
  if (!r.diagnostics.hasErrors()) {
    if (auto why = r.mesh.validate(); !why.empty()) {
      r.diagnostics.error(file, "invalid mesh: " + why);
    } else {
      const std::size_t before = r.mesh.triangleCount();
      const RepairCounts rc = repairTriangles(r.mesh);
      if (rc.degenerate + rc.duplicate > 0)
        r.diagnostics.warning(file, "repaired: dropped " + std::to_string(rc.degenerate) + " degenerate and " +
                                        std::to_string(rc.duplicate) + " duplicate triangles of " +
                                        std::to_string(before));
      if (rc.uvOutside > 0)
        r.diagnostics.warning(file, std::to_string(rc.uvOutside) +
                                        " vertices have texture coordinates outside [0, 1] (tolerated: the texture "
                                        "repeats, as glTF's default sampler does)");
      if (r.mesh.triangleCount() == 0)
        r.diagnostics.error(file, before == 0 ? "tile has no triangles" : "tile has no triangles left after repair");
    }
  }
  if (options.fillPadding && !r.diagnostics.hasErrors()) {
    Diagnostics fill;
    const retex::PaddingFillStats st = retex::fillAtlasPadding(r.mesh, options.jpegQuality, fill);
    r.mesh.texturesFilled = st.complete;
    for (auto& item : fill.items) item.file = file;
    r.diagnostics.merge(fill);
    if (st.texturesFilled)
      r.diagnostics.info(file, "padding filled in " + std::to_string(st.texturesFilled) + " textures (" +
                                   std::to_string(st.texelsFilled) + " texels), " + std::to_string(st.bytesBefore) +
                                   " -> " + std::to_string(st.bytesAfter) + " bytes");
  }
  if (r.diagnostics.hasErrors()) r.mesh = Mesh{};
  return r;
}

std::size_t estimateReadBytes(const SourceRecord& source) {
  // Compressed input expands: JPEG about 10x when decoded, geometry about 3x while parsed.
  return std::size_t(source.inputBytes) * 12 + (8u << 20);
}

}  // namespace citylod
