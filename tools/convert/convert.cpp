#include "tools/convert/convert.h"

#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include "stages/ingest/osgb/osgb_reader.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod {

namespace {

json boxOf(const Box3& b) {
  // 3D Tiles box: centre, then three half-axis vectors; a little slack for quantization.
  const auto c = b.center();
  double h[3];
  for (int i = 0; i < 3; ++i) h[i] = std::max(0.5 * (b.max[i] - b.min[i]), 0.0) * 1.0005 + 0.01;
  return json::array({c[0], c[1], c[2], h[0], 0, 0, 0, h[1], 0, 0, 0, h[2]});
}

struct TileOut {
  json root;
  Box3 bounds;
  double error = 0;
  std::size_t nodes = 0, failed = 0;
};

// Builds the JSON of node i and its subtree; writes every content file.
json convertNode(const std::vector<OsgbPyramidNode>& nodes, std::size_t i, const fs::path& out, const fs::path& rel,
                 const ConvertOptions& opt, Box3& boundsOut, double& errorOut, TileOut& t,
                 const std::shared_ptr<spdlog::logger>& log) {
  const auto& n = nodes[i];
  json j;
  Box3 b = n.bounds;
  double childError = 0;
  json kids = json::array();
  for (std::size_t c : n.children) {
    Box3 cb;
    double ce = 0;
    kids.push_back(convertNode(nodes, c, out, rel, opt, cb, ce, t, log));
    b.extend(cb);
    childError = std::max(childError, ce);
  }
  double ge = 0;
  if (!n.children.empty()) {
    const double r = n.boundingRadius > 0 ? n.boundingRadius
                                          : 0.5 * std::hypot(n.bounds.max[0] - n.bounds.min[0],
                                                             n.bounds.max[1] - n.bounds.min[1],
                                                             n.bounds.max[2] - n.bounds.min[2]);
    ge = n.pixelRange > 0 ? 2 * r * opt.maxScreenSpaceError / n.pixelRange : r;
  }
  ge = std::max(ge, childError);
  if (n.mesh.triangleCount() > 0) {
    Diagnostics d;
    const auto bytes = encodeNode(n.mesh, opt.exportOptions, d);
    if (d.hasErrors() || bytes.empty()) {
      ++t.failed;
      log->error("{}: {}", n.file, d.summary());
    } else {
      const fs::path name = rel / (fs::path(n.file).stem().string() + (opt.exportOptions.b3dm ? ".b3dm" : ".glb"));
      fs::create_directories((out / name).parent_path());
      std::ofstream o(out / name, std::ios::binary);
      o.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
      j["content"] = {{"uri", name.generic_string()}};
      ++t.nodes;
    }
  }
  if (b.empty()) b = n.bounds;
  j["boundingVolume"] = {{"box", boxOf(b)}};
  j["geometricError"] = ge;
  if (!kids.empty()) j["children"] = kids;
  boundsOut = b;
  errorOut = ge;
  return j;
}

}  // namespace

ConvertSummary convertAsIs(const std::string& input, const std::string& output, const ConvertOptions& opt,
                           std::shared_ptr<spdlog::logger> log) {
  ConvertSummary s;
  IngestOptions io;
  io.format = "osgb";
  io.georef = opt.georef;
  const IngestPlan plan = planInput(input, io);
  for (const auto& d : plan.diagnostics.items)
    if (d.severity == Severity::Warning) log->warn("{}: {}", d.file, d.message);
  if (plan.diagnostics.hasErrors())
    throw std::invalid_argument(input + ": cannot convert\n" + plan.diagnostics.summary());  // exit 2: unusable input
  if (plan.sources.empty()) throw std::runtime_error(input + ": no ContextCapture OSGB tiles found\n" + plan.diagnostics.summary());
  const fs::path out(output);
  fs::create_directories(out);
  std::vector<TileOut> tiles(plan.sources.size());
  std::optional<tbb::global_control> gc;
  if (opt.threads) gc.emplace(tbb::global_control::max_allowed_parallelism, opt.threads);
  tbb::parallel_for(std::size_t(0), plan.sources.size(), [&](std::size_t i) {
    const SourceRecord& src = plan.sources[i];
    const fs::path tileDir = src.files.empty() ? fs::path(input) / "Data" / src.name : fs::path(src.files[0]).parent_path();
    Diagnostics d;
    auto nodes = readOsgbPyramid(src, tileDir.string(), d);
    if (plan.datasetShift != std::array<double, 3>{0, 0, 0})  // coordinates in the SRS (--srs, no metadata.xml)
      for (auto& n : nodes) {
        for (std::size_t k = 0; k < n.mesh.positions.size(); ++k) n.mesh.positions[k] -= plan.datasetShift[k % 3];
        for (int k = 0; k < 3; ++k) n.boundingCenter[std::size_t(k)] -= plan.datasetShift[std::size_t(k)];
        n.bounds = n.mesh.bounds();
      }
    for (const auto& item : d.items)
      if (item.severity == Severity::Error) log->error("{}: {}", item.file, item.message);
    TileOut& t = tiles[i];
    t.failed += std::size_t(std::count_if(d.items.begin(), d.items.end(), [](const Diagnostic& x) { return x.severity == Severity::Error; }));
    if (nodes.empty()) return;
    t.root = convertNode(nodes, 0, out, fs::path("tiles") / src.name, opt, t.bounds, t.error, t, log);
    log->info("converted {}: {} files", src.name, t.nodes);
  });
  json children = json::array();
  Box3 all;
  double ge = 0;
  for (auto& t : tiles) {
    s.nodes += t.nodes;
    s.failedFiles += t.failed;
    if (t.root.is_null()) continue;
    ++s.tiles;
    all.extend(t.bounds);
    ge = std::max(ge, t.error);
    children.push_back(std::move(t.root));
  }
  if (children.empty()) throw std::runtime_error(input + ": no tile could be converted");
  const double diag = std::hypot(all.max[0] - all.min[0], all.max[1] - all.min[1], all.max[2] - all.min[2]);
  json root = {{"boundingVolume", {{"box", boxOf(all)}}}, {"geometricError", std::max(ge, diag / 8)},
               {"refine", "REPLACE"}, {"children", children}};
  if (plan.georef.valid) root["transform"] = plan.georef.ecefFromLocal;
  json ts = {{"asset", {{"version", opt.exportOptions.b3dm ? "1.0" : "1.1"}, {"generator", "citylod convert"}}},
             {"geometricError", std::max(ge, diag / 8) * 2},
             {"root", root}};
  s.tilesetPath = (out / "tileset.json").string();
  std::ofstream o(s.tilesetPath);
  o << ts.dump(1) << "\n";
  s.ok = s.failedFiles == 0;
  return s;
}

}  // namespace citylod
