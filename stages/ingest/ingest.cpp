#include "stages/ingest/ingest.h"
#include "stages/retexture/padding.h"

#include <filesystem>

#include "stages/ingest/mesh_repair.h"
#include "stages/ingest/obj/obj_reader.h"
#include "stages/ingest/osgb/osgb_reader.h"
#include "stages/ingest/ply/ply_reader.h"
#include "stages/ingest/tiles3d/tiles3d_reader.h"

namespace fs = std::filesystem;

namespace citylod {

namespace {
std::string detectFormat(const fs::path& p) {
  std::error_code ec;
  if (fs::is_regular_file(p, ec)) {
    const auto ext = p.extension().string();
    if (ext == ".ply" || ext == ".PLY") return "ply";
    if (ext == ".json") return "3dtiles";
    if (ext == ".obj" || ext == ".OBJ") return "obj";
    if (ext == ".osgb") return "osgb";
    return {};
  }
  if (!fs::is_directory(p, ec)) return {};
  if (fs::exists(p / "tileset.json")) return "3dtiles";
  // Look at the tile folders: OSGB or OBJ inside Data/Tile_* (or Tile_* directly).
  for (const auto& base : {p / "Data", p}) {
    if (!fs::is_directory(base, ec)) continue;
    for (const auto& d : fs::directory_iterator(base, ec)) {
      if (!d.is_directory() || d.path().filename().string().rfind("Tile_", 0) != 0) continue;
      for (const auto& f : fs::directory_iterator(d.path(), ec)) {
        const auto ext = f.path().extension().string();
        if (ext == ".osgb") return "osgb";
        if (ext == ".obj" || ext == ".OBJ") return "obj";
      }
    }
  }
  for (const auto& f : fs::directory_iterator(p, ec))
    if (f.path().extension() == ".ply") return "ply";
  return {};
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
                                          ? "cannot tell the input format (expected a ContextCapture OSGB or OBJ "
                                            "production folder, a .ply file, or a tileset.json)"
                                          : "unknown input format '" + format + "'");
    return plan;
  }
  plan.format = format;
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
