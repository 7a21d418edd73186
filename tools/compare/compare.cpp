// `citylod compare`: render the reference and each candidate level from the same viewpoints and
// score the pairs (see compare.h and README.md).
//
// Frames. Everything is drawn in one local, Z-up frame in metres: the reference's. For an input
// production that is the ingest dataset frame (ENU at the SRS origin; georef.ecefFromLocal maps
// it to ECEF); for a reference tileset it is the frame of its root tile (the root transform maps
// it to ECEF). A candidate tile's contents go through the candidate's accumulated tile transforms
// to ECEF and from there into the reference frame, so a tileset whose root transform differs
// (the `convert` output, or one written in ECEF) lands in the same place. When either side is not
// georeferenced (no ECEF transform) both are compared in their own root frames.
#include "tools/compare/compare.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <tbb/parallel_for.h>

#include "engine/core/mat4.h"
#include "stages/gltf/glb.h"
#include "stages/ingest/ingest.h"
#include "stages/ingest/tiles3d/content.h"

namespace citylod::compare {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

constexpr double kPi = 3.14159265358979323846;

// ---- tileset walking -------------------------------------------------------------------------

struct TsNode {
  std::ptrdiff_t parent = -1;
  double geometricError = 0;
  bool additive = false;
  std::vector<std::string> contents;  // absolute paths of b3dm/glb contents
  Mat4 world = kIdentity;             // tile frame -> the top tileset's frame (root transform included)
  Mat4 gltfUpFix = kYUpToZUp;
  std::vector<std::size_t> children;
  bool hasBox = false;
  std::array<double, 12> box{};       // in the tile frame
  bool hasSphere = false;
  std::array<double, 4> sphere{};
  int contentDepth = 0;               // ancestors with content
  bool contentLeaf = false;           // has content, no descendant has content
};

struct TsTree {
  std::vector<TsNode> nodes;  // 0 = root
  std::string path;
};

bool readJsonFile(const fs::path& p, json& j, Diagnostics& d) {
  std::ifstream in(p);
  if (!in) {
    d.error(p.string(), "cannot open");
    return false;
  }
  try {
    in >> j;
  } catch (const std::exception& e) {
    d.error(p.string(), std::string("not valid JSON: ") + e.what());
    return false;
  }
  return true;
}

Mat4 gltfUpOf(const json& ts) {
  if (ts.contains("asset") && ts["asset"].is_object() && ts["asset"].contains("gltfUpAxis") &&
      ts["asset"]["gltfUpAxis"].is_string() && ts["asset"]["gltfUpAxis"].get<std::string>() == "Z")
    return kIdentity;
  return kYUpToZUp;
}

void walkTile(const json& t, const fs::path& dir, const Mat4& parentWorld, const Mat4& upFix, bool parentAdditive,
              std::ptrdiff_t parent, TsTree& tree, Diagnostics& d, int guard) {
  if (!t.is_object() || guard > 64) {
    d.error(tree.path, "malformed tile (or external tilesets nested too deep)");
    return;
  }
  const std::size_t id = tree.nodes.size();
  tree.nodes.emplace_back();
  {
    TsNode& n = tree.nodes.back();
    n.parent = parent;
    n.gltfUpFix = upFix;
    n.geometricError = t.value("geometricError", 0.0);
    n.additive = t.contains("refine") ? t["refine"] == "ADD" : parentAdditive;
    Mat4 local = kIdentity;
    if (t.contains("transform") && t["transform"].is_array() && t["transform"].size() == 16)
      for (std::size_t i = 0; i < 16; ++i) local[i] = t["transform"][i].get<double>();
    n.world = mul(parentWorld, local);
    if (t.contains("boundingVolume") && t["boundingVolume"].is_object()) {
      const json& bv = t["boundingVolume"];
      if (bv.contains("box") && bv["box"].is_array() && bv["box"].size() == 12) {
        n.hasBox = true;
        for (std::size_t i = 0; i < 12; ++i) n.box[i] = bv["box"][i].get<double>();
      } else if (bv.contains("sphere") && bv["sphere"].is_array() && bv["sphere"].size() == 4) {
        n.hasSphere = true;
        for (std::size_t i = 0; i < 4; ++i) n.sphere[i] = bv["sphere"][i].get<double>();
      }
    }
  }
  if (parent >= 0) tree.nodes[std::size_t(parent)].children.push_back(id);
  std::vector<std::string> uris;
  const auto addUri = [&](const json& c) {
    if (!c.is_object()) return;
    if (c.contains("uri") && c["uri"].is_string()) uris.push_back(c["uri"].get<std::string>());
    else if (c.contains("url") && c["url"].is_string()) uris.push_back(c["url"].get<std::string>());
  };
  if (t.contains("content")) addUri(t["content"]);
  if (t.contains("contents") && t["contents"].is_array())
    for (const auto& c : t["contents"]) addUri(c);
  const Mat4 world = tree.nodes[id].world;
  const bool additive = tree.nodes[id].additive;
  for (const auto& u : uris) {
    const fs::path p = (dir / u).lexically_normal();
    if (p.extension() == ".json") {
      json ext;
      if (!readJsonFile(p, ext, d) || !ext.contains("root")) continue;
      walkTile(ext["root"], p.parent_path(), world, gltfUpOf(ext), additive, std::ptrdiff_t(id), tree, d, guard + 1);
    } else {
      tree.nodes[id].contents.push_back(p.string());
    }
  }
  if (t.contains("children") && t["children"].is_array())
    for (const auto& c : t["children"]) walkTile(c, dir, world, upFix, additive, std::ptrdiff_t(id), tree, d, guard + 1);
}

bool loadTree(const std::string& path, TsTree& tree, Diagnostics& d) {
  fs::path p(path);
  if (fs::is_directory(p)) p /= "tileset.json";
  tree.path = p.string();
  json ts;
  if (!readJsonFile(p, ts, d)) return false;
  if (!ts.contains("root")) {
    d.error(p.string(), "no root tile");
    return false;
  }
  walkTile(ts["root"], p.parent_path(), kIdentity, gltfUpOf(ts), false, -1, tree, d, 0);
  // Content depths (parents come before children in visiting order) and content leaves.
  for (std::size_t i = 1; i < tree.nodes.size(); ++i) {
    const TsNode& par = tree.nodes[std::size_t(tree.nodes[i].parent)];
    tree.nodes[i].contentDepth = par.contentDepth + (par.contents.empty() ? 0 : 1);
  }
  std::vector<char> below(tree.nodes.size(), 0);  // some descendant has content
  for (std::size_t i = tree.nodes.size(); i-- > 0;) {
    TsNode& n = tree.nodes[i];
    n.contentLeaf = !n.contents.empty() && !below[i];
    if (n.parent >= 0 && (below[i] || !n.contents.empty())) below[std::size_t(n.parent)] = 1;
  }
  return !tree.nodes.empty();
}

bool isGeoreferenced(const Mat4& ecefFromFrame) {
  return std::sqrt(ecefFromFrame[12] * ecefFromFrame[12] + ecefFromFrame[13] * ecefFromFrame[13] +
                   ecefFromFrame[14] * ecefFromFrame[14]) > 1e6;
}

bool isTilesetPath(const std::string& p) {
  const fs::path path(p);
  return path.extension() == ".json" || (fs::is_directory(path) && fs::exists(path / "tileset.json") &&
                                         !fs::exists(path / "metadata.xml"));
}

// ---- bytes of a content ----------------------------------------------------------------------

struct ContentBytes {
  std::size_t total = 0, texture = 0;
};

ContentBytes contentBytes(const std::string& path) {
  ContentBytes b;
  std::ifstream in(path, std::ios::binary);
  std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  b.total = bytes.size();
  std::size_t off = 0, size = bytes.size();
  std::string err, warn;
  if (size >= 4 && std::equal(bytes.begin(), bytes.begin() + 4, "b3dm")) {
    B3dmView bv;
    if (!parseB3dm(bytes.data(), size, bv, err, warn)) return b;
    off = bv.glbOffset;
    size = bv.glbSize;
  }
  GlbView g;
  if (!parseGlb(bytes.data() + off, size, g, err, warn)) return b;
  try {
    const json j = json::parse(g.json);
    if (!j.contains("images")) return b;
    for (const auto& im : j["images"]) {
      if (im.contains("bufferView") && j.contains("bufferViews")) {
        const std::size_t v = im["bufferView"].get<std::size_t>();
        if (v < j["bufferViews"].size()) b.texture += j["bufferViews"][v].value("byteLength", std::size_t(0));
      } else if (im.contains("uri") && im["uri"].is_string()) {
        const std::string u = im["uri"].get<std::string>();
        if (u.rfind("data:", 0) == 0) {
          b.texture += u.size() * 3 / 4;  // base64
        } else {
          std::error_code ec;
          const auto s = fs::file_size(fs::path(path).parent_path() / u, ec);
          if (!ec) {
            b.texture += std::size_t(s);
            b.total += std::size_t(s);
          }
        }
      }
    }
  } catch (const std::exception&) {
  }
  return b;
}

// ---- views -----------------------------------------------------------------------------------

std::string fmt(double v, int prec = 2) {
  if (std::isnan(v)) return "-";
  if (std::isinf(v)) return "inf";
  std::ostringstream s;
  s << std::fixed << std::setprecision(prec) << v;
  return s.str();
}

json num(double v) {
  if (std::isnan(v)) return nullptr;
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  return v;
}

void writePng(const std::string& file, const Render& r) {
  cv::Mat img(r.height, r.width, CV_8UC3);
  for (int y = 0; y < r.height; ++y)
    for (int x = 0; x < r.width; ++x) {
      const std::size_t p = std::size_t(y) * std::size_t(r.width) + std::size_t(x);
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(r.rgb[3 * p + 2], r.rgb[3 * p + 1], r.rgb[3 * p]);
    }
  cv::imwrite(file, img);
}

// Distance from `eye` to an axis-aligned box (0 inside).
double boxDistance(const Box3& b, const std::array<double, 3>& eye) {
  double s = 0;
  for (std::size_t k = 0; k < 3; ++k) {
    const double d = std::max({b.min[k] - eye[k], 0.0, eye[k] - b.max[k]});
    s += d * d;
  }
  return std::sqrt(s);
}

}  // namespace

double viewDistance(double geometricError, const CompareOptions& o) {
  return geometricError * o.height / (2 * std::tan(o.fovYDeg * kPi / 360) * o.sse);
}

std::vector<Camera> viewpoints(const Scene& ref, double distance, const CompareOptions& o) {
  std::vector<Camera> cams;
  const Box3 b = ref.bounds();
  if (b.empty()) return cams;
  const double side = std::max(1e-3, 2 * distance * std::tan(o.fovYDeg * kPi / 360));
  const double sx = b.max[0] - b.min[0], sy = b.max[1] - b.min[1];
  const int nx = std::clamp(int(std::ceil(sx / side)), 1, 4096), ny = std::clamp(int(std::ceil(sy / side)), 1, 4096);
  const double cw = sx / nx, ch = sy / ny;
  std::map<std::size_t, std::vector<float>> cellZ;  // cell index -> vertex heights (ordered: deterministic)
  for (const auto& c : ref.chunks)
    for (std::size_t v = 0; v < c.positions.size() / 3; ++v) {
      const double x = c.positions[3 * v] + ref.origin[0], y = c.positions[3 * v + 1] + ref.origin[1];
      const int ix = std::clamp(int((x - b.min[0]) / std::max(cw, 1e-9)), 0, nx - 1);
      const int iy = std::clamp(int((y - b.min[1]) / std::max(ch, 1e-9)), 0, ny - 1);
      cellZ[std::size_t(iy) * std::size_t(nx) + std::size_t(ix)].push_back(c.positions[3 * v + 2]);
    }
  std::vector<std::size_t> cells;
  for (const auto& [k, z] : cellZ) cells.push_back(k);
  const std::size_t want = std::min(cells.size(), std::size_t(std::max(1, o.maxTargets)));
  const double near = std::max(0.01, distance * 0.01);
  const double fov = o.fovYDeg * kPi / 180, el = o.elevationDeg * kPi / 180;
  for (std::size_t i = 0; i < want; ++i) {
    const std::size_t cell = cells[std::size_t((double(i) + 0.5) * double(cells.size()) / double(want))];
    std::vector<float>& z = cellZ[cell];
    std::nth_element(z.begin(), z.begin() + std::ptrdiff_t(z.size() / 2), z.end());
    const double tz = z[z.size() / 2] + ref.origin[2];
    const double tx = b.min[0] + (double(cell % std::size_t(nx)) + 0.5) * cw;
    const double ty = b.min[1] + (double(cell / std::size_t(nx)) + 0.5) * ch;
    Camera c;
    c.width = o.width;
    c.height = o.height;
    c.fovYRadians = fov;
    c.nearPlane = near;
    c.target = {tx, ty, tz};
    if (o.nadir) {
      c.eye = {tx, ty, tz + distance};
      c.up = {0, 1, 0};
      cams.push_back(c);
    }
    c.up = {0, 0, 1};
    for (int a = 0; a < o.azimuths; ++a) {
      const double az = 2 * kPi * a / o.azimuths;
      c.eye = {tx + distance * std::cos(el) * std::sin(az), ty + distance * std::cos(el) * std::cos(az),
               tz + distance * std::sin(el)};
      cams.push_back(c);
    }
  }
  return cams;
}

namespace {

// ---- reference -------------------------------------------------------------------------------

/// The reference scene, in its own frame, and where that frame lies in ECEF.
struct Reference {
  Scene scene;
  Mat4 ecefFromFrame = kIdentity;
  bool georeferenced = false;
};

/// A reference tileset: its content leaves, in the frame of its root tile. False (diagnosed)
/// when the tileset does not load.
bool loadReferenceTileset(const std::string& reference, Reference& ref, Diagnostics& diags) {
  TsTree rt;
  if (!loadTree(reference, rt, diags)) return false;
  ref.ecefFromFrame = rt.nodes[0].world;
  ref.georeferenced = isGeoreferenced(ref.ecefFromFrame);
  const Mat4 frameFromTop = rigidInverse(ref.ecefFromFrame);
  std::vector<std::pair<std::size_t, std::string>> leaves;
  for (std::size_t i = 0; i < rt.nodes.size(); ++i)
    if (rt.nodes[i].contentLeaf)
      for (const auto& c : rt.nodes[i].contents) leaves.emplace_back(i, c);
  std::vector<Mesh> meshes(leaves.size());
  std::vector<Diagnostics> ld(leaves.size());
  tbb::parallel_for(std::size_t(0), leaves.size(), [&](std::size_t i) {
    const TsNode& n = rt.nodes[leaves[i].first];
    tiles3d::ContentPlacement pl{mul(frameFromTop, n.world), n.gltfUpFix};
    if (!tiles3d::readContentFile(leaves[i].second, pl, IngestOptions{}, meshes[i], ld[i])) meshes[i] = Mesh{};
  });
  for (std::size_t i = 0; i < leaves.size(); ++i) {
    diags.merge(ld[i]);
    if (i == 0 && !meshes[i].positions.empty()) ref.scene.origin = {meshes[i].positions[0], meshes[i].positions[1], 0};
    addMesh(ref.scene, meshes[i], kIdentity);
    meshes[i] = Mesh{};
  }
  return true;
}

/// A reference input production, read by stages/ingest, in its dataset frame. False (diagnosed)
/// when it has no readable tiles.
bool loadReferenceInput(const std::string& reference, Reference& ref, Diagnostics& diags) {
  IngestOptions io;
  const IngestPlan plan = planInput(reference, io);
  diags.merge(plan.diagnostics);
  if (plan.diagnostics.hasErrors() || plan.sources.empty()) {
    diags.error(reference, "reference input has no readable tiles");
    return false;
  }
  ref.georeferenced = plan.georef.valid;
  ref.ecefFromFrame = plan.georef.ecefFromLocal;
  bool first = true;
  for (const auto& src : plan.sources) {
    IngestResult r = readTile(src, plan, io);
    diags.merge(r.diagnostics);
    if (r.mesh.positions.empty()) continue;
    if (first) ref.scene.origin = {r.mesh.positions[0], r.mesh.positions[1], 0};
    first = false;
    addMesh(ref.scene, r.mesh, kIdentity);
  }
  return true;
}

// ---- candidate -------------------------------------------------------------------------------

/// One content of the candidate: its file, bytes and (once loaded) its chunk of the scene.
struct Content {
  std::size_t node;
  std::string path;
  ContentBytes bytes;
  std::size_t triangles = 0;
  std::size_t chunk = 0;
  Box3 bounds;
};

struct Candidate {
  TsTree tree;
  bool georeferenced = false;
  Mat4 frameFromTop = kIdentity;  ///< reference frame <- the candidate's top frame
  std::vector<Content> contents;  ///< every content, one chunk each, in visiting order
  int maxDepth = -1;              ///< deepest content depth
  Scene scene;                    ///< the contents, in the reference frame
  std::size_t loadFailed = 0;     ///< contents (or their textures) that did not load
};

/// Loads the candidate's tree and counts its contents' bytes. The reference frame is reached via
/// ECEF when both sides are georeferenced, else through the candidate's root frame. False
/// (diagnosed) when the tileset does not load or has no content.
bool loadCandidateTree(const std::string& candidate, const Reference& ref, Candidate& cand, Diagnostics& diags) {
  if (!loadTree(candidate, cand.tree, diags)) return false;
  const TsTree& ct = cand.tree;
  cand.georeferenced = isGeoreferenced(ct.nodes[0].world);
  cand.frameFromTop = (ref.georeferenced && cand.georeferenced) ? rigidInverse(ref.ecefFromFrame) : rigidInverse(ct.nodes[0].world);
  std::vector<Content>& contents = cand.contents;
  for (std::size_t i = 0; i < ct.nodes.size(); ++i)
    for (const auto& c : ct.nodes[i].contents) contents.push_back({i, c, {}, 0, 0, {}});
  tbb::parallel_for(std::size_t(0), contents.size(), [&](std::size_t i) { contents[i].bytes = contentBytes(contents[i].path); });
  for (const auto& n : ct.nodes)
    if (!n.contents.empty()) cand.maxDepth = std::max(cand.maxDepth, n.contentDepth);
  if (cand.maxDepth < 0) {
    diags.error(candidate, "candidate tileset has no content");
    return false;
  }
  return true;
}

/// The levels to score: options.levels, or every level of the candidate. False (diagnosed) when
/// a level does not exist or --view-errors does not give one error per level.
bool scoredLevels(const std::string& candidate, int maxDepth, const CompareOptions& o, std::vector<int>& levels,
                  Diagnostics& diags) {
  levels = o.levels;
  if (levels.empty())
    for (int d = 0; d <= maxDepth; ++d) levels.push_back(d);
  for (int d : levels)
    if (d < 0 || d > maxDepth) {
      diags.error(candidate, "no level " + std::to_string(d) + " (levels 0.." + std::to_string(maxDepth) + ")");
      return false;
    }
  if (!o.viewErrors.empty() && o.viewErrors.size() != levels.size()) {
    diags.error(candidate, "--view-errors needs one error per scored level (" + std::to_string(levels.size()) + ")");
    return false;
  }
  return true;
}

/// Level d: the tiles with content at content depth d, plus the content leaves above it.
bool inLevel(const TsNode& n, int d) {
  return !n.contents.empty() && (n.contentDepth == d || (n.contentLeaf && n.contentDepth < d));
}

/// The error a level of error 0 is viewed at: half the smallest non-zero level error (tiles' or
/// --view-errors'), else a thousandth of the reference's diagonal (at least 5 cm).
double zeroErrorClamp(const TsTree& ct, const CompareOptions& o, const Scene& refScene) {
  double smallestError = std::numeric_limits<double>::infinity();
  for (const auto& n : ct.nodes)
    if (!n.contents.empty() && n.geometricError > 0) smallestError = std::min(smallestError, n.geometricError);
  for (double e : o.viewErrors)
    if (e > 0) smallestError = std::min(smallestError, e);
  const Box3 rb = refScene.bounds();
  const double diag = std::hypot(rb.max[0] - rb.min[0], rb.max[1] - rb.min[1], rb.max[2] - rb.min[2]);
  return std::isfinite(smallestError) ? smallestError / 2 : std::max(0.05, diag / 1000);
}

/// Reads every content into the candidate's scene (one chunk each, in the reference frame) and
/// sets each content's triangles, bounds and chunk; counts what did not load.
void loadCandidateContents(Candidate& cand, Diagnostics& diags) {
  std::vector<Content>& contents = cand.contents;
  std::vector<Mesh> meshes(contents.size());
  std::vector<Diagnostics> ld(contents.size());
  std::vector<char> ok(contents.size(), 0);
  tbb::parallel_for(std::size_t(0), contents.size(), [&](std::size_t i) {
    const TsNode& n = cand.tree.nodes[contents[i].node];
    tiles3d::ContentPlacement pl{mul(cand.frameFromTop, n.world), n.gltfUpFix};
    ok[i] = tiles3d::readContentFile(contents[i].path, pl, IngestOptions{}, meshes[i], ld[i]) ? 1 : 0;
  });
  for (std::size_t i = 0; i < contents.size(); ++i) {
    diags.merge(ld[i]);
    if (!ok[i]) {
      ++cand.loadFailed;
      meshes[i] = Mesh{};
    }
    contents[i].triangles = meshes[i].triangleCount();
    contents[i].bounds = meshes[i].bounds();
    contents[i].chunk = cand.scene.chunks.size();
    cand.loadFailed += addMesh(cand.scene, meshes[i], kIdentity) ? 1 : 0;
    meshes[i] = Mesh{};
  }
}

// ---- scoring ---------------------------------------------------------------------------------

/// The candidate chunks drawn from a camera.
using ChunkMask = std::function<std::vector<std::uint8_t>(const Camera&)>;

/// Renders the reference and the candidate (its chunks per `mask`) from every camera, pools the
/// pairs' statistics into `row` and appends one JSON object per view to `viewsJson`; writes the
/// renders as PNG under options.dumpImages when set.
void scoreViews(const Scene& refScene, const Scene& candScene, const CompareOptions& o, LevelScore& row,
                const std::vector<Camera>& cams, const ChunkMask& mask, json& viewsJson) {
  row.views = cams.size();
  row.minViewPsnr = std::numeric_limits<double>::infinity();
  for (std::size_t v = 0; v < cams.size(); ++v) {
    const Render a = renderSupersampled(refScene, cams[v], o.supersample);
    const std::vector<std::uint8_t> m = mask(cams[v]);
    const Render b = renderSupersampled(candScene, cams[v], o.supersample, &m);
    const PairStats s = scorePair(a, b);
    row.stats.add(s);
    if (s.bothCovered) row.minViewPsnr = std::min(row.minViewPsnr, s.psnr());
    viewsJson.push_back({{"eye", cams[v].eye}, {"target", cams[v].target}, {"psnr", num(s.psnr())}, {"ssim", num(s.ssim())},
                         {"coverage", s.coverage()}, {"extra", s.extra()}});
    if (!o.dumpImages.empty()) {
      fs::create_directories(o.dumpImages);
      std::string tag = row.label;
      std::replace(tag.begin(), tag.end(), ' ', '_');
      std::replace(tag.begin(), tag.end(), '@', 'v');
      writePng((fs::path(o.dumpImages) / ("level" + tag + "_view" + std::to_string(v) + "_ref.png")).string(), a);
      writePng((fs::path(o.dumpImages) / ("level" + tag + "_view" + std::to_string(v) + "_cand.png")).string(), b);
    }
  }
}

/// A scored level's viewing error and distance, for the whole-tileset rows.
struct ViewClass {
  int level;
  double error, distance;
};

/// One row per scored level: its contents' nodes, triangles and bytes, the distance its error
/// sets and (unless bytes only) its scores, into rep.rows and `rowsJson`; returns each level's
/// view class.
std::vector<ViewClass> scoreLevels(const Scene& refScene, const Candidate& cand, const std::vector<int>& levels,
                                   double zeroError, const CompareOptions& o, CompareReport& rep, json& rowsJson) {
  std::vector<ViewClass> classes;
  for (std::size_t li = 0; li < levels.size(); ++li) {
    const int d = levels[li];
    LevelScore row;
    row.level = d;
    row.label = std::to_string(d);
    std::vector<std::uint8_t> mask(cand.scene.chunks.size(), 0);
    for (const auto& c : cand.contents) {
      const TsNode& n = cand.tree.nodes[c.node];
      if (!inLevel(n, d)) continue;
      ++row.nodes;
      row.triangles += c.triangles;
      row.textureBytes += c.bytes.texture;
      row.geometryBytes += c.bytes.total - c.bytes.texture;
      if (n.contentDepth == d) row.geometricError = std::max(row.geometricError, n.geometricError);
      if (!o.bytesOnly) mask[c.chunk] = 1;
    }
    row.viewError = o.viewErrors.empty() ? row.geometricError : o.viewErrors[li];
    if (row.viewError <= 0) row.viewError = zeroError;
    row.distance = viewDistance(row.viewError, o);
    classes.push_back({d, row.viewError, row.distance});
    json views = json::array();
    if (!o.bytesOnly)
      scoreViews(refScene, cand.scene, o, row, viewpoints(refScene, row.distance, o), [&](const Camera&) { return mask; },
                 views);
    rowsJson.push_back({{"label", row.label}, {"level", d}, {"nodes", row.nodes}, {"triangles", row.triangles},
                        {"geometryBytes", row.geometryBytes}, {"textureBytes", row.textureBytes},
                        {"bytes", row.geometryBytes + row.textureBytes}, {"geometricError", row.geometricError},
                        {"viewError", row.viewError}, {"distance", row.distance}, {"viewCount", row.views},
                        {"psnr", num(row.stats.psnr())}, {"ssim", num(row.stats.ssim())},
                        {"coverage", row.stats.coverage()}, {"extra", row.stats.extra()},
                        {"minViewPsnr", num(row.views ? row.minViewPsnr : std::nan(""))}, {"views", views}});
    rep.rows.push_back(std::move(row));
  }
  return classes;
}

/// Every candidate node's bounds in the reference frame: its declared box (or sphere), else the
/// union of its subtree's contents.
std::vector<Box3> nodeBounds(const Candidate& cand) {
  const TsTree& ct = cand.tree;
  std::vector<Box3> nb(ct.nodes.size());
  for (const auto& c : cand.contents) nb[c.node].extend(c.bounds);
  for (std::size_t i = ct.nodes.size(); i-- > 0;) {
    const TsNode& n = ct.nodes[i];
    const Mat4 f = mul(cand.frameFromTop, n.world);
    if (n.hasBox) {
      Box3 b;
      for (int k = 0; k < 8; ++k) {
        std::array<double, 3> p{n.box[0], n.box[1], n.box[2]};
        for (std::size_t a = 0; a < 3; ++a) {
          const double s = (k >> a) & 1 ? 1.0 : -1.0;
          for (std::size_t j = 0; j < 3; ++j) p[j] += s * n.box[3 + 3 * a + j];
        }
        const auto q = transformPoint(f, p.data());
        b.extend(q.data());
      }
      nb[i] = b;
    } else if (n.hasSphere) {
      const auto q = transformPoint(f, n.sphere.data());
      Box3 b;
      const double lo[3] = {q[0] - n.sphere[3], q[1] - n.sphere[3], q[2] - n.sphere[3]};
      const double hi[3] = {q[0] + n.sphere[3], q[1] + n.sphere[3], q[2] + n.sphere[3]};
      b.extend(lo);
      b.extend(hi);
      nb[i] = b;
    }
    if (n.parent >= 0 && !n.hasBox && !n.hasSphere) nb[std::size_t(n.parent)].extend(nb[i]);
  }
  return nb;
}

/// The whole tileset refined at options.tilesetSse, seen from the viewpoints of each scored
/// level (`classes`): per camera the 3D Tiles refinement rule from the root picks the contents.
/// One row per level into rep.rows and `rowsJson`, counting the distinct contents drawn.
void scoreTilesetSse(const Scene& refScene, const Candidate& cand, const std::vector<ViewClass>& classes,
                     const CompareOptions& o, CompareReport& rep, json& rowsJson) {
  const TsTree& ct = cand.tree;
  const std::vector<Content>& contents = cand.contents;
  const std::vector<Box3> nb = nodeBounds(cand);
  std::vector<std::vector<std::size_t>> nodeChunks(ct.nodes.size());
  for (const auto& c : contents) nodeChunks[c.node].push_back(&c - contents.data());
  const double k = o.height / (2 * std::tan(o.fovYDeg * kPi / 360));
  for (const auto& vc : classes) {
    LevelScore row;
    row.level = vc.level;
    row.label = "sse " + fmt(o.tilesetSse, 0) + " @ " + std::to_string(vc.level);
    row.viewError = vc.error;
    row.distance = vc.distance;
    std::set<std::size_t> used;
    const auto select = [&](const Camera& cam) {
      std::vector<std::uint8_t> m(cand.scene.chunks.size(), 0);
      std::vector<std::size_t> stack{0};
      while (!stack.empty()) {
        const std::size_t i = stack.back();
        stack.pop_back();
        const TsNode& n = ct.nodes[i];
        const double dist = std::max(1e-6, boxDistance(nb[i], cam.eye));
        const bool refine = !n.children.empty() && n.geometricError * k / dist > o.tilesetSse;
        if (!refine || n.additive)
          for (std::size_t ci : nodeChunks[i]) {
            m[contents[ci].chunk] = 1;
            used.insert(ci);
          }
        if (refine)
          for (auto it = n.children.rbegin(); it != n.children.rend(); ++it) stack.push_back(*it);
      }
      return m;
    };
    json views = json::array();
    scoreViews(refScene, cand.scene, o, row, viewpoints(refScene, row.distance, o), select, views);
    for (std::size_t ci : used) {
      ++row.nodes;
      row.triangles += contents[ci].triangles;
      row.textureBytes += contents[ci].bytes.texture;
      row.geometryBytes += contents[ci].bytes.total - contents[ci].bytes.texture;
    }
    rowsJson.push_back({{"label", row.label}, {"level", row.level}, {"sse", o.tilesetSse}, {"nodes", row.nodes},
                        {"triangles", row.triangles}, {"geometryBytes", row.geometryBytes},
                        {"textureBytes", row.textureBytes}, {"bytes", row.geometryBytes + row.textureBytes},
                        {"viewError", row.viewError}, {"distance", row.distance}, {"viewCount", row.views},
                        {"psnr", num(row.stats.psnr())}, {"ssim", num(row.stats.ssim())},
                        {"coverage", row.stats.coverage()}, {"extra", row.stats.extra()},
                        {"minViewPsnr", num(row.views ? row.minViewPsnr : std::nan(""))}, {"views", views}});
    rep.rows.push_back(std::move(row));
  }
}

// ---- report ----------------------------------------------------------------------------------

/// The report's text: inputs, view setup and one line per row.
std::string reportText(const std::string& reference, const std::string& candidate, const CompareReport& rep,
                       const CompareOptions& o, std::size_t loadFailed) {
  std::ostringstream t;
  t << "reference: " << reference << " (" << rep.referenceTriangles << " triangles)\n";
  t << "candidate: " << candidate << "\n";
  t << "views: " << o.width << "x" << o.height << " px, fovY " << fmt(o.fovYDeg, 0) << " deg, distance = error * "
    << o.height << " / (2 tan(fovY/2) * " << fmt(o.sse, 0) << " px); " << o.maxTargets << " targets x ("
    << (o.nadir ? "nadir + " : "") << o.azimuths << " at " << fmt(o.elevationDeg, 0) << " deg)";
  if (o.supersample > 1) t << "; " << o.supersample << "x" << o.supersample << " samples per pixel, box-filtered";
  t << "\n";
  t << std::left << std::setw(14) << "level" << std::right << std::setw(6) << "nodes" << std::setw(11) << "triangles"
    << std::setw(12) << "geom bytes" << std::setw(12) << "tex bytes" << std::setw(9) << "error" << std::setw(9)
    << "dist m" << std::setw(7) << "views" << std::setw(8) << "PSNR" << std::setw(8) << "SSIM" << std::setw(9)
    << "covered" << std::setw(8) << "extra" << "\n";
  for (const auto& r : rep.rows) {
    t << std::left << std::setw(14) << r.label << std::right << std::setw(6) << r.nodes << std::setw(11) << r.triangles
      << std::setw(12) << r.geometryBytes << std::setw(12) << r.textureBytes << std::setw(9) << fmt(r.viewError, 3)
      << std::setw(9) << fmt(r.distance, 1) << std::setw(7) << r.views << std::setw(8)
      << (r.views ? fmt(r.stats.psnr()) : "-") << std::setw(8) << (r.views ? fmt(r.stats.ssim(), 4) : "-")
      << std::setw(9) << (r.views ? fmt(r.stats.coverage(), 4) : "-") << std::setw(8)
      << (r.views ? fmt(r.stats.extra(), 4) : "-") << "\n";
  }
  if (loadFailed) t << loadFailed << " content file(s) or texture(s) did not load (see diagnostics)\n";
  return t.str();
}

}  // namespace

CompareReport runCompare(const std::string& reference, const std::string& candidate, const CompareOptions& o) {
  CompareReport rep;
  Diagnostics& diags = rep.diagnostics;

  Reference ref;
  // Bytes only: the reference is not read (its frame is not needed to count bytes).
  if (!o.bytesOnly &&
      !(isTilesetPath(reference) ? loadReferenceTileset(reference, ref, diags) : loadReferenceInput(reference, ref, diags))) {
    rep.exitCode = 2;
    return rep;
  }
  rep.referenceTriangles = ref.scene.triangles();
  if (rep.referenceTriangles == 0 && !o.bytesOnly) {
    diags.error(reference, "reference has no triangles");
    rep.exitCode = 2;
    return rep;
  }

  Candidate cand;
  std::vector<int> levels;
  if (!loadCandidateTree(candidate, ref, cand, diags) || !scoredLevels(candidate, cand.maxDepth, o, levels, diags)) {
    rep.exitCode = 2;
    return rep;
  }
  const double zeroError = zeroErrorClamp(cand.tree, o, ref.scene);
  cand.scene.origin = ref.scene.origin;
  if (!o.bytesOnly) loadCandidateContents(cand, diags);

  json rowsJson = json::array();
  const std::vector<ViewClass> classes = scoreLevels(ref.scene, cand, levels, zeroError, o, rep, rowsJson);
  if (o.tilesetSse > 0 && !o.bytesOnly) scoreTilesetSse(ref.scene, cand, classes, o, rep, rowsJson);

  rep.json = {{"reference", reference},
              {"candidate", candidate},
              {"referenceTriangles", rep.referenceTriangles},
              {"frame", ref.georeferenced && cand.georeferenced ? "reference local frame via ECEF" : "each tileset's root frame"},
              {"options",
               {{"width", o.width}, {"height", o.height}, {"fovYDeg", o.fovYDeg}, {"sse", o.sse},
                {"maxTargets", o.maxTargets}, {"azimuths", o.azimuths}, {"elevationDeg", o.elevationDeg},
                {"nadir", o.nadir}, {"zeroErrorClamp", zeroError}, {"supersample", o.supersample}}},
              {"levels", rowsJson},
              {"contentsFailed", cand.loadFailed}};
  rep.text = reportText(reference, candidate, rep, o, cand.loadFailed);
  rep.exitCode = cand.loadFailed || diags.hasErrors() ? 1 : 0;
  return rep;
}

}  // namespace citylod::compare
