// Re-cutting leaves into the quadtree's cells (stages/recut, engine/recut_phase; issue 21 item 2):
// the cut keeps the surface (area, UVs) and puts bit-identical vertices on both sides of a cell
// side; textures are kept by index; overrun strips are folded back; the alignment check tells
// ContextCapture-like grids from misaligned ones; and whole builds of a synthetic city re-tiled
// on a 10°-rotated and an irregular offset grid (OBJ tiles of another size, written by this test)
// stay within 0.35 of the level below at target 0.25, share bit-identical cell sides at every level
// of the store (the cracks tool: under 1% of border vertices without twin, see README), and have at
// least as many levels as the aligned build; a rerun reuses every record and writes the same
// files, and switching it off equals a build that never re-cut. Seams between leaves whose shared
// vertices are not bit-identical are welded when a cell's pieces are merged. 3D Tiles input:
// production5 tiles re-tiled and written as CesiumLab-style b3dm (every glTF integer a float), and
// the Mars landform set re-tiled as JPL writes it (tests/common/tiles3d_writer.h), built and
// checked against the input as it is (cracks, levels, ratios, `citylod check`, inspect = build).
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "engine/recut_phase.h"
#include "storage/tile_store.h"
#include "stages/ingest/ingest.h"
#include "stages/recut/recut.h"
#include "tests/common/output_hash.h"
#include "tests/common/tiles3d_writer.h"
#include "tools/cracks/cracks.h"

using namespace citylod;
namespace fs = std::filesystem;

namespace {

using Vec3 = std::array<double, 3>;

/// A textured grid over [x0, x1] x [y0, y1], rotated by `angle` (radians) about (x0, y0), height
/// z = f(x, y); UV a linear function of the unrotated coordinates; `textures` textures, face k
/// using texture k % textures.
Mesh gridMesh(double x0, double y0, double x1, double y1, int nx, int ny, double angle = 0, int textures = 1) {
  Mesh m;
  const double c = std::cos(angle), s = std::sin(angle);
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      const double u = x0 + (x1 - x0) * i / nx, v = y0 + (y1 - y0) * j / ny;
      const double x = x0 + c * (u - x0) - s * (v - y0), y = y0 + s * (u - x0) + c * (v - y0);
      m.positions.insert(m.positions.end(), {x, y, 0.3 * std::sin(0.2 * x) + 0.01 * y});
      m.uvs.insert(m.uvs.end(), {float(0.01 * (x - 3 * y)), float(0.02 * (y + x))});
    }
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const auto a = std::uint32_t(j * (nx + 1) + i), b = a + 1, cc = a + std::uint32_t(nx + 1), d = cc + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, cc});
      const auto t = std::uint32_t((j * nx + i) % textures);
      m.faceTexture.insert(m.faceTexture.end(), {t, t});
    }
  for (int t = 0; t < textures; ++t) {
    Texture tx;
    tx.format = ImageFormat::Jpeg;
    tx.width = tx.height = 4;
    tx.channels = 3;
    tx.bytes = {0xFF, 0xD8, std::uint8_t(t)};
    m.textures.push_back(tx);
  }
  return m;
}

QuadtreeFrame frame10() {  // cells of 10 m at level 2, from the origin
  QuadtreeFrame f;
  f.rootSize = 40;
  f.leafLevel = 2;
  return f;
}

double xyArea(const Mesh& m) {
  double a = 0;
  for (std::size_t t = 0; t < m.triangleCount(); ++t) {
    const double* p = &m.positions[3 * m.indices[3 * t]];
    const double* q = &m.positions[3 * m.indices[3 * t + 1]];
    const double* r = &m.positions[3 * m.indices[3 * t + 2]];
    a += 0.5 * ((q[0] - p[0]) * (r[1] - p[1]) - (r[0] - p[0]) * (q[1] - p[1]));
  }
  return a;
}

/// Vertex positions of `m` exactly on the plane coord[axis] == v.
std::set<Vec3> onPlane(const Mesh& m, int axis, double v) {
  std::set<Vec3> out;
  for (std::size_t i = 0; i < m.vertexCount(); ++i)
    if (m.positions[3 * i + axis] == v) out.insert({m.positions[3 * i], m.positions[3 * i + 1], m.positions[3 * i + 2]});
  return out;
}

}  // namespace

TEST(Recut, CutKeepsTheSurfaceAndSharedSidesAreBitIdentical) {
  const QuadtreeFrame f = frame10();
  for (double angle : {0.0, 0.1745329, 0.7}) {
    const Mesh leaf = gridMesh(3.3, 4.1, 27.9, 23.7, 17, 13, angle);
    const auto pieces = recut::cutByGrid(leaf, f, 2);
    ASSERT_GE(pieces.size(), 6u);
    double area = 0;
    std::map<TileKey, const Mesh*> byCell;
    for (const auto& p : pieces) {
      ASSERT_EQ(p.mesh.validate(), "");
      byCell[p.cell] = &p.mesh;
      area += xyArea(p.mesh);
      const auto box = recut::cellBox(p.cell, f);
      for (std::size_t i = 0; i < p.mesh.vertexCount(); ++i) {
        const double x = p.mesh.positions[3 * i], y = p.mesh.positions[3 * i + 1];
        // Inside its cell; beyond the root square's sides geometry stays with the edge cell.
        const bool inX = (x >= box[0] || box[0] == 0) && (x <= box[2] || box[2] == 40);
        const bool inY = (y >= box[1] || box[1] == 0) && (y <= box[3] || box[3] == 40);
        ASSERT_TRUE(inX && inY) << p.cell.name() << " " << x << " " << y;
        // UVs interpolated: the same linear function of the position as the leaf's.
        EXPECT_NEAR(p.mesh.uvs[2 * i], 0.01 * (x - 3 * y), 2e-6);
        EXPECT_NEAR(p.mesh.uvs[2 * i + 1], 0.02 * (y + x), 2e-6);
      }
    }
    EXPECT_NEAR(area, xyArea(leaf), 1e-9 * std::abs(xyArea(leaf)));
    // Every shared side: the same vertices, bit for bit, from both cells.
    std::size_t sides = 0;
    for (const auto& [k, m] : byCell) {
      const auto box = recut::cellBox(k, f);
      if (auto e = byCell.find(TileKey{k.level, k.x + 1, k.y}); e != byCell.end()) {
        const auto a = onPlane(*m, 0, box[2]), b = onPlane(*e->second, 0, box[2]);
        EXPECT_EQ(a, b) << k.name() << " east side, angle " << angle;
        EXPECT_FALSE(a.empty());
        ++sides;
      }
      if (auto n = byCell.find(TileKey{k.level, k.x, k.y + 1}); n != byCell.end()) {
        EXPECT_EQ(onPlane(*m, 1, box[3]), onPlane(*n->second, 1, box[3])) << k.name() << " north side, angle " << angle;
        ++sides;
      }
    }
    EXPECT_GE(sides, 5u);
    // Deterministic.
    const auto again = recut::cutByGrid(leaf, f, 2);
    ASSERT_EQ(again.size(), pieces.size());
    for (std::size_t i = 0; i < pieces.size(); ++i) EXPECT_EQ(recut::meshHash(again[i].mesh), recut::meshHash(pieces[i].mesh));
  }
}

TEST(Recut, TwoLeavesCrossingACellSideGetTheSameCutPoints) {
  // Two leaves sharing a border edge that crosses the cell side x = 10: both cut it at the same point.
  const QuadtreeFrame f = frame10();
  Mesh a = gridMesh(2, 2, 18, 9, 5, 3, 0.2);
  Mesh b;  // the same grid's top row of vertices as b's bottom row: a second grid continuing it
  {
    b = gridMesh(2, 9, 18, 16, 5, 3, 0.2);
    // Rotated about its own corner: put b's bottom row exactly on a's top row.
    for (int i = 0; i <= 5; ++i)
      for (int c = 0; c < 3; ++c) b.positions[3 * i + c] = a.positions[3 * (3 * 6 + i) + c];
  }
  const auto pa = recut::cutByGrid(a, f, 2), pb = recut::cutByGrid(b, f, 2);
  std::set<Vec3> sa, sb;
  for (const auto& p : pa)
    for (const auto& v : onPlane(p.mesh, 0, 10.0)) sa.insert(v);
  for (const auto& p : pb)
    for (const auto& v : onPlane(p.mesh, 0, 10.0)) sb.insert(v);
  // The shared edge's cut point is in both.
  std::size_t common = 0;
  for (const auto& v : sa) common += sb.count(v);
  EXPECT_GE(common, 1u);
}

namespace {

/// Open edges of `m` (edges of one triangle, vertices by exact position).
std::size_t openEdges(const Mesh& m) {
  std::map<Vec3, std::uint32_t> id;
  std::vector<std::uint32_t> w(m.vertexCount());
  for (std::size_t v = 0; v < m.vertexCount(); ++v)
    w[v] = id.emplace(Vec3{m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]}, std::uint32_t(id.size()))
               .first->second;
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> uses;
  for (std::size_t t = 0; t < m.triangleCount(); ++t)
    for (std::size_t e = 0; e < 3; ++e) {
      const auto a = w[m.indices[3 * t + e]], b = w[m.indices[3 * t + (e + 1) % 3]];
      ++uses[{std::min(a, b), std::max(a, b)}];
    }
  std::size_t n = 0;
  for (const auto& u : uses) n += u.second == 1;
  return n;
}

/// Two leaves sharing the border edge a's top row = b's bottom row, both crossing the cell side
/// x = 10; b's copy of the shared row moved by `noise` metres (as float positions relative to each
/// tile's own RTC_CENTER leave it). Per cell, the pieces of a and b merged with `weld`.
std::map<TileKey, Mesh> seamCells(double noise, double weld) {
  const QuadtreeFrame f = frame10();
  const Mesh a = gridMesh(2, 2, 18, 9, 40, 3, 0.2);
  Mesh b = gridMesh(2, 9, 18, 16, 40, 3, 0.2);
  for (int i = 0; i <= 40; ++i)
    for (int c = 0; c < 3; ++c) b.positions[std::size_t(3 * i + c)] = a.positions[std::size_t(3 * (3 * 41 + i) + c)] + (c < 2 ? noise : 0.0);
  std::map<TileKey, std::vector<Mesh>> byCell;
  for (const Mesh* m : std::initializer_list<const Mesh*>{&a, &b})
    for (auto& p : recut::cutByGrid(*m, f, 2)) byCell[p.cell].push_back(std::move(p.mesh));
  std::map<TileKey, Mesh> out;
  for (auto& [k, ps] : byCell) out[k] = recut::mergePieces(std::move(ps), recut::cellBox(k, f), weld);
  return out;
}

}  // namespace

// Seams between leaves whose shared vertices are not bit-identical (3D Tiles: float positions
// relative to each tile's RTC_CENTER, transforms, quantization) are welded when the pieces of a
// cell are merged: the merged cell has the open edges of a bit-identical input (but for the edge on
// either side of where the seam meets a cell side), the vertices on the cell's sides are the cut's
// (bit-identical from both cells), and an exact input is unchanged.
TEST(Recut, SeamsBetweenLeavesAreWeldedWithoutMovingTheCellSides) {
  const auto exact = seamCells(0, recut::kWeldTolerance), exactNoWeld = seamCells(0, 0);
  const auto noisy = seamCells(3e-6, recut::kWeldTolerance), noisyNoWeld = seamCells(3e-6, 0);
  ASSERT_EQ(exact.size(), 4u);  // cells (0, 0), (1, 0), (0, 1), (1, 1)
  ASSERT_EQ(noisy.size(), exact.size());
  std::size_t seamCellsSeen = 0;
  for (const auto& [k, m] : exact) {
    ASSERT_EQ(m.validate(), "");
    EXPECT_EQ(recut::meshHash(m), recut::meshHash(exactNoWeld.at(k))) << k.name() << ": an exact seam is left as it is";
    const Mesh& n = noisy.at(k);
    ASSERT_EQ(n.validate(), "");
    // Closed but for the edge on either side of where the seam meets a cell side (the two cut
    // points there lie on the side and stay as the cut made them; the seam meets two sides of
    // cell (0, 1), one of (0, 0) and of (1, 1)).
    std::cout << k.name() << ": open edges exact " << openEdges(m) << ", noisy welded " << openEdges(n)
              << ", noisy unwelded " << openEdges(noisyNoWeld.at(k)) << "\n";
    EXPECT_LE(openEdges(n), openEdges(m) + (k == TileKey{2, 0, 1} ? 4 : 2)) << k.name() << ": the noisy seam is closed";
    if (openEdges(noisyNoWeld.at(k)) > openEdges(m) + 4) {
      ++seamCellsSeen;
      EXPECT_GE(openEdges(noisyNoWeld.at(k)) - openEdges(n), 10u) << k.name();
    }
    // The vertices on the cell's sides are the cut's, unmoved.
    const auto box = recut::cellBox(k, frame10());
    for (int axis = 0; axis < 2; ++axis)
      for (double v : {box[std::size_t(axis)], box[std::size_t(axis + 2)]})
        EXPECT_EQ(onPlane(n, axis, v), onPlane(noisyNoWeld.at(k), axis, v)) << k.name() << " side " << axis << " " << v;
  }
  EXPECT_GE(seamCellsSeen, 2u) << "the seam crosses two cells and is open there without the weld";
  // Neighbours still share their sides bit for bit.
  for (const auto& [k, m] : noisy) {
    const auto box = recut::cellBox(k, frame10());
    if (auto e = noisy.find(TileKey{k.level, k.x + 1, k.y}); e != noisy.end()) {
      EXPECT_EQ(onPlane(m, 0, box[2]), onPlane(e->second, 0, box[2])) << k.name();
      EXPECT_FALSE(onPlane(m, 0, box[2]).empty());
    }
    if (auto u = noisy.find(TileKey{k.level, k.x, k.y + 1}); u != noisy.end()) {
      EXPECT_EQ(onPlane(m, 1, box[3]), onPlane(u->second, 1, box[3])) << k.name();
    }
  }
}

TEST(Recut, TexturesKeptByIndexAndLeavesMergedPerCell) {
  const QuadtreeFrame f = frame10();
  std::vector<std::pair<TileKey, Mesh>> leaves;
  leaves.emplace_back(TileKey{2, 0, 0}, gridMesh(1, 1, 14, 9, 8, 6, 0, 3));   // crosses x = 10
  leaves.emplace_back(TileKey{2, 1, 0}, gridMesh(12, 2, 19, 8, 4, 4, 0, 2));  // inside cell (1, 0)
  recut::RecutOptions o;
  const auto cells = recut::recutLeaves(leaves, f, o, 2);
  ASSERT_EQ(cells.size(), 2u);
  EXPECT_EQ(cells[0].first, (TileKey{2, 0, 0}));
  EXPECT_EQ(cells[1].first, (TileKey{2, 1, 0}));
  const Mesh& east = cells[1].second;
  ASSERT_EQ(east.validate(), "");
  // The east cell holds the first leaf's piece (its 3 textures used there) and the second leaf (2).
  EXPECT_EQ(east.textures.size(), 5u);
  std::set<std::uint8_t> ids;
  for (auto t : east.faceTexture) {
    ASSERT_LT(t, east.textures.size());
    ids.insert(east.textures[t].bytes[2]);
  }
  EXPECT_EQ(ids, (std::set<std::uint8_t>{0, 1, 2}));
  // Same result whatever order the leaves come in.
  std::swap(leaves[0], leaves[1]);
  const auto again = recut::recutLeaves(leaves, f, o, 2);
  for (std::size_t i = 0; i < cells.size(); ++i) EXPECT_EQ(recut::meshHash(again[i].second), recut::meshHash(cells[i].second));
  // Records round-trip.
  const auto blob = recut::encodeMeshBlob(east);
  const auto back = recut::decodeMeshBlob(blob);
  ASSERT_TRUE(back);
  EXPECT_EQ(recut::meshHash(*back), recut::meshHash(east));
  EXPECT_FALSE(recut::decodeMeshBlob(blob.substr(0, blob.size() - 1)));
}

TEST(Recut, OverrunStripsAreFoldedBackAndLargerOverrunsKept) {
  const QuadtreeFrame f = frame10();
  recut::RecutOptions o;  // tolerance 0.25
  // A leaf of cell (0, 0) overrunning its east side by 0.17 m (ContextCapture-like): one cell.
  std::vector<std::pair<TileKey, Mesh>> cc{{TileKey{2, 0, 0}, gridMesh(0.5, 0.5, 10.17, 9.5, 9, 9)}};
  auto r = recut::recutLeaves(cc, f, o, 2);
  ASSERT_EQ(r.size(), 1u);
  EXPECT_EQ(r[0].first, (TileKey{2, 0, 0}));
  EXPECT_NEAR(r[0].second.bounds().max[0], 10.17, 1e-12);  // the strip stays with it
  // Overrunning by 1 m: the strip is a cell's content of its own.
  cc[0].second = gridMesh(0.5, 0.5, 11.0, 9.5, 9, 9);
  r = recut::recutLeaves(cc, f, o, 2);
  ASSERT_EQ(r.size(), 2u);
  EXPECT_EQ(r[0].second.bounds().max[0], 10.0);
}

TEST(Recut, AlignmentTellsContextCaptureGridsFromMisalignedOnes) {
  const QuadtreeFrame f = frame10();
  std::vector<recut::LeafExtent> leaves;
  for (std::uint32_t x = 0; x < 3; ++x)
    for (std::uint32_t y = 0; y < 2; ++y) {
      Box3 b;
      const double lo[3] = {10.0 * x - 0.17, 10.0 * y - 0.12, 0}, hi[3] = {10.0 * x + 10.17, 10.0 * y + 10.1, 5};
      b.extend(lo), b.extend(hi);
      leaves.push_back({TileKey{2, x, y}, b});
    }
  auto a = recut::checkAlignment(leaves, f, 0.25);
  EXPECT_FALSE(a.misaligned) << a.why;
  EXPECT_NEAR(a.maxOverrun, 0.17, 1e-12);
  EXPECT_EQ(recut::recutLevel(leaves, f), 2);
  // A rotated tiling: the boxes overrun their cells by metres and overlap.
  auto rot = leaves;
  for (auto& l : rot) l.bounds.min[0] -= 0.9, l.bounds.max[0] += 0.9;
  a = recut::checkAlignment(rot, f, 0.25);
  EXPECT_TRUE(a.misaligned);
  EXPECT_EQ(a.overrunning, 6u);
  EXPECT_GT(a.overlapping, 0u);
  // A leaf placed above the leaf level.
  auto off = leaves;
  off.resize(1);
  off[0].key = TileKey{1, 0, 0};
  off[0].bounds = Box3{};
  EXPECT_TRUE(recut::checkAlignment(off, f, 0.25).misaligned);
  // A frame placed deeper than the tiles are large: cells of about a tile.
  QuadtreeFrame deep = f;
  deep.leafLevel = 4;  // 2.5 m cells, 10 m tiles
  EXPECT_EQ(recut::recutLevel(leaves, deep), 2);
}

TEST(Recut, TreeAboveTheLeaves) {
  std::set<TileKey> internal;
  std::map<TileKey, int> pending;
  std::vector<TileKey> ready;
  recutTree({TileKey{2, 0, 0}, TileKey{2, 1, 0}, TileKey{2, 3, 3}}, internal, pending, ready);
  EXPECT_EQ(internal, (std::set<TileKey>{TileKey{0, 0, 0}, TileKey{1, 0, 0}, TileKey{1, 1, 1}}));
  EXPECT_EQ(pending[(TileKey{0, 0, 0})], 2);
  EXPECT_EQ(ready.size(), 2u);
}

// ---- whole builds: a synthetic city re-tiled on other grids, as OBJ tiles -------------------

namespace {

const std::string kBin = std::string(CITYLOD_BIN_DIR) + "/citylod";

int run(const std::string& cmd) { return std::system(cmd.c_str()); }

/// Writes `tiles` as an OBJ tile folder (Data/Tile_+XXX_+YYY/ with .obj, .mtl, one JPEG per
/// texture) with `metadata` copied beside it.
void writeObjTiles(const fs::path& out, const fs::path& metadata, const std::vector<std::pair<TileKey, Mesh>>& tiles) {
  fs::create_directories(out / "Data");
  fs::copy_file(metadata, out / "metadata.xml", fs::copy_options::overwrite_existing);
  for (const auto& [k, m] : tiles) {
    char name[64];
    std::snprintf(name, sizeof name, "Tile_+%03u_+%03u", k.x, k.y);
    const fs::path dir = out / "Data" / name;
    fs::create_directories(dir);
    {
      std::ofstream mtl(dir / (std::string(name) + ".mtl"));
      for (std::size_t t = 0; t < m.textures.size(); ++t) {
        mtl << "newmtl m" << t << "\nKd 1 1 1\nmap_Kd t" << t << ".jpg\n";
        std::ofstream(dir / ("t" + std::to_string(t) + ".jpg"), std::ios::binary)
            .write(reinterpret_cast<const char*>(m.textures[t].bytes.data()), std::streamsize(m.textures[t].bytes.size()));
      }
    }
    std::FILE* fp = std::fopen((dir / (std::string(name) + ".obj")).c_str(), "w");
    std::fprintf(fp, "mtllib %s.mtl\n", name);
    for (std::size_t v = 0; v < m.vertexCount(); ++v)
      std::fprintf(fp, "v %.17g %.17g %.17g\n", m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]);
    for (std::size_t v = 0; v < m.vertexCount(); ++v)
      std::fprintf(fp, "vt %.9g %.9g\n", double(m.uvs[2 * v]), 1.0 - double(m.uvs[2 * v + 1]));  // OBJ: v up
    for (std::size_t t = 0; t < m.textures.size(); ++t) {
      std::fprintf(fp, "usemtl m%zu\n", t);
      for (std::size_t f = 0; f < m.triangleCount(); ++f) {
        if (m.faceTexture[f] != t) continue;
        const auto a = m.indices[3 * f] + 1, b = m.indices[3 * f + 1] + 1, c = m.indices[3 * f + 2] + 1;
        std::fprintf(fp, "f %u/%u %u/%u %u/%u\n", a, a, b, b, c, c);
      }
    }
    std::fclose(fp);
  }
}

/// The production at `in` as build reads it, all tiles in one mesh (dataset frame).
Mesh readWhole(const fs::path& in) {
  IngestOptions o;
  o.fillPadding = false;
  const IngestPlan plan = planInput(in.string(), o);
  Mesh all;
  for (const auto& s : plan.sources) {
    IngestResult r = readTile(s, plan, o);
    EXPECT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    all.append(std::move(r.mesh));
  }
  return all;
}

void rotate(Mesh& m, double angle, double cx, double cy) {
  const double c = std::cos(angle), s = std::sin(angle);
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const double x = m.positions[3 * v] - cx, y = m.positions[3 * v + 1] - cy;
    m.positions[3 * v] = cx + c * x - s * y;
    m.positions[3 * v + 1] = cy + s * x + c * y;
  }
}

/// Re-tiles `whole` on a grid of `size` metres from (ox, oy), turned by `angle` about (cx, cy);
/// `irregular`: in every other row, pairs of neighbouring tiles become one tile twice as wide.
std::vector<std::pair<TileKey, Mesh>> retile(Mesh whole, double size, double ox, double oy, double angle, double cx,
                                             double cy, bool irregular = false) {
  rotate(whole, angle, cx, cy);
  QuadtreeFrame g;
  g.originX = ox;
  g.originY = oy;
  g.leafLevel = 4;
  g.rootSize = size * 16;
  std::vector<std::pair<TileKey, Mesh>> out;
  for (auto& p : recut::cutByGrid(whole, g, 4)) {
    rotate(p.mesh, -angle, cx, cy);
    out.emplace_back(p.cell, std::move(p.mesh));
  }
  if (irregular) {
    std::map<TileKey, Mesh> merged;
    for (auto& [k, m] : out) {
      const TileKey to = k.y % 2 ? TileKey{k.level, k.x & ~1u, k.y} : k;
      merged[to].append(std::move(m));
    }
    out.clear();
    for (auto& [k, m] : merged) out.emplace_back(k, std::move(m));
  }
  return out;
}

/// In the store of a finished build: every two nodes of one level sharing a cell side have the
/// same vertices on it, bit for bit (the LOD build's locked borders are the re-cut cells' sides).
/// Returns the number of sides compared.
std::size_t expectSharedSidesIdentical(const fs::path& storePath, const std::string& what) {
  TileStore::Options so;
  so.path = storePath.string();
  so.readOnly = true;
  auto store = TileStore::open(so);
  auto txn = store->read();
  const auto man = nlohmann::json::parse(*txn.getMeta("manifest"));
  QuadtreeFrame f;
  f.originX = man["frame"]["origin"][0];
  f.originY = man["frame"]["origin"][1];
  f.rootSize = man["frame"]["root_size"];
  f.leafLevel = man["frame"]["leaf_level"];
  std::set<TileKey> keys;
  for (const auto& n : txn.listNodes())
    if (n.triangles) keys.insert(n.key);
  std::size_t sides = 0;
  for (const auto& k : keys)
    for (int axis = 0; axis < 2; ++axis) {
      const TileKey nb = axis == 0 ? TileKey{k.level, k.x + 1, k.y} : TileKey{k.level, k.x, k.y + 1};
      if (!keys.count(nb)) continue;
      const auto a = txn.getMesh(k, false), b = txn.getMesh(nb, false);
      const double v = recut::cellBox(k, f)[axis == 0 ? 2 : 3];
      const auto sa = onPlane(*a, axis, v), sb = onPlane(*b, axis, v);
      EXPECT_EQ(sa, sb) << what << ": " << k.name() << " / " << nb.name();
      sides += sa.empty() ? 0 : 1;
    }
  return sides;
}

struct BuildFacts {
  nlohmann::json report;
  std::vector<std::uint64_t> triangles;  ///< per store level, root first
  int outputLevels = 0;
  cracks::CracksReport cracks;
};

BuildFacts build(const fs::path& dir, const fs::path& input, const std::string& extra = "",
                 const std::string& lod = "lod:\n  target_ratio: 0.25\n  keep_pieces_below: 0\n") {
  std::ofstream(dir / "run.yaml") << "input: " << input.string() << "\noutput: out\npipeline: [ingest, lod, export]\n"
                                  << lod << extra;
  EXPECT_EQ(run(kBin + " build -c " + (dir / "run.yaml").string() + " > " + (dir / "build.log").string() + " 2>&1"), 0)
      << "see " << (dir / "build.log");
  BuildFacts b;
  std::ifstream rf(dir / "out" / "report.json");
  b.report = nlohmann::json::parse(rf);
  for (const auto& l : b.report["levels"]) b.triangles.push_back(l["triangles"].get<std::uint64_t>());
  b.outputLevels = b.report["merge"]["exported"]["levels"].get<int>();
  cracks::CracksOptions o;
  o.checkError = false;
  b.cracks = cracks::runCracks((dir / "out" / "tileset.json").string(), o);
  return b;
}

/// The acceptance: every parent level at most 0.35 of the level below, no crack.
void expectAcceptance(const BuildFacts& b, const std::string& what) {
  std::cout << what << ": triangles per level (root first):";
  for (auto t : b.triangles) std::cout << " " << t;
  std::cout << "; output levels " << b.outputLevels << "\n" << b.cracks.text;
  ASSERT_GE(b.triangles.size(), 2u);
  for (std::size_t l = 0; l + 1 < b.triangles.size(); ++l)
    EXPECT_LE(double(b.triangles[l]), 0.35 * double(b.triangles[l + 1])) << what << " level " << l;
  EXPECT_FALSE(b.cracks.diagnostics.hasErrors()) << b.cracks.text;
  // Rebuilt levels: the cell sides are common borders. Not yet all of them: a few vertices per
  // level (< 1%, gaps of centimetres; stages/recut/README.md "Known limits") lack their twin.
  for (const auto& d : b.cracks.depths)
    EXPECT_LE(100 * d.rebuilt.withoutTwin, d.rebuilt.checked) << what << " depth " << d.depth << "\n" << b.cracks.text;
}

}  // namespace

TEST(Recut, RetiledSyntheticCityBuildsIntoARealPyramid) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "recut" / "city";
  fs::remove_all(dir);
  fs::create_directories(dir);
  ASSERT_EQ(run(kBin + " synth " + (dir / "synth").string() +
                " --tiles-x 4 --tiles-y 4 --seed 5 --texture-size 128 --ground-cells 64 --buildings 3 > " +
                (dir / "synth.log").string() + " 2>&1"),
            0);
  // The grid-aligned build: the reference.
  fs::create_directories(dir / "aligned");
  const BuildFacts aligned = build(dir / "aligned", dir / "synth");
  EXPECT_FALSE(aligned.report["recut"]["active"].get<bool>());  // auto: aligned, not re-cut
  expectAcceptance(aligned, "aligned");

  const Mesh whole = readWhole(dir / "synth");
  const Box3 b = whole.bounds();
  const double cx = 0.5 * (b.min[0] + b.max[0]), cy = 0.5 * (b.min[1] + b.max[1]);
  struct Case {
    const char* name;
    double size, ox, oy, angle;
    bool irregular;
  };
  for (const Case& c : {Case{"rotated", 85, b.min[0] - 60, b.min[1] - 60, 10 * M_PI / 180, false},
                        Case{"offset", 70, b.min[0] - 23, b.min[1] - 41, 0, true}}) {
    const fs::path cd = dir / c.name;
    fs::create_directories(cd);
    writeObjTiles(cd / "in", dir / "synth" / "metadata.xml", retile(whole, c.size, c.ox, c.oy, c.angle, cx, cy, c.irregular));
    const BuildFacts r = build(cd, cd / "in");
    std::cout << c.name << " recut: " << r.report["recut"].dump() << "\n";
    expectAcceptance(r, c.name);
    EXPECT_TRUE(r.report["recut"]["active"].get<bool>()) << c.name;
    EXPECT_GE(expectSharedSidesIdentical(cd / "out" / ".store", c.name), 20u) << c.name;
    EXPECT_GE(r.triangles.size(), aligned.triangles.size()) << c.name;
    EXPECT_GE(r.outputLevels, aligned.outputLevels) << c.name;
    if (std::string(c.name) == "rotated") {
      ASSERT_TRUE(r.report["recut"]["active"].get<bool>());
      // Rerun: every cut and cell reused, the same files.
      const auto first = test_support::hashOutput(cd / "out");
      ASSERT_EQ(run(kBin + " build -c " + (cd / "run.yaml").string() + " > " + (cd / "rerun.log").string() + " 2>&1"), 0);
      std::ifstream rf(cd / "out" / "report.json");
      const auto again = nlohmann::json::parse(rf);
      EXPECT_EQ(again["recut"]["cuts_done"], 0);
      EXPECT_EQ(again["recut"]["cells_built"], 0);
      EXPECT_EQ(test_support::hashOutput(cd / "out"), first);
      // Switched off: the input tiles are the leaves again, as a build that never re-cut.
      fs::create_directories(cd / "fresh-off");
      const BuildFacts fresh = build(cd / "fresh-off", cd / "in", "ingest:\n  recut: off\n");
      std::ofstream(cd / "run.yaml", std::ios::app) << "ingest:\n  recut: off\n";
      ASSERT_EQ(run(kBin + " build -c " + (cd / "run.yaml").string() + " > " + (cd / "off.log").string() + " 2>&1"), 0);
      EXPECT_EQ(test_support::hashOutput(cd / "out"), test_support::hashOutput(cd / "fresh-off" / "out"));
      std::cout << "rotated, recut off: triangles per level:";
      for (auto t : fresh.triangles) std::cout << " " << t;
      std::cout << "\n";
    }
  }
}


// A measurement, not part of the suite (minutes): production5 re-tiled on a 10°-rotated grid of
// 85 m tiles and on an irregular offset grid of 70 m (every other row in 140 m tiles), built with
// the re-cut (auto) and without (off), against the grid-aligned build; target ratio 0.25, stitch on.
// Run: build/bin/test_recut --gtest_also_run_disabled_tests --gtest_filter='*MeasureProduction5*'
TEST(Recut, DISABLED_MeasureProduction5Retiled) {
  const fs::path data = fs::path(CITYLOD_DATA_DIR) / "cc-osgb-production5";
  if (!fs::exists(data / "metadata.xml")) GTEST_SKIP() << "no " << data;
  const fs::path dir = fs::path(std::getenv("RECUT_MEASURE_DIR") ? std::getenv("RECUT_MEASURE_DIR") : "/tmp/recut-p5");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string lod = "stitch:\n  enabled: true\n";
  // RECUT_MEASURE_LOD: the lod section instead (one line, e.g. 'lod: {target_ratio: 0.25,
  // max_error_fraction: 0.05, keep_pieces_below: 0}').
  const std::string lodSection =
      std::getenv("RECUT_MEASURE_LOD") ? std::string(std::getenv("RECUT_MEASURE_LOD")) + "\n" : "lod:\n  target_ratio: 0.25\n";
  auto measure = [&](const fs::path& d, const fs::path& in, const std::string& extra) {
    fs::create_directories(d);
    const BuildFacts f = build(d, in, extra, lodSection);
    std::cout << "== " << d.filename().string() << ": pyramid triangles (root first):";
    for (auto t : f.triangles) std::cout << " " << t;
    std::cout << "\n   ratios:";
    for (std::size_t l = 0; l + 1 < f.triangles.size(); ++l) std::cout << " " << double(f.triangles[l]) / double(f.triangles[l + 1]);
    std::cout << "\n   output levels " << f.outputLevels << ", wall " << f.report["wall_seconds"] << " s, recut "
              << (f.report.contains("recut") ? f.report["recut"].dump() : "-") << "\n" << f.cracks.text;
  };
  measure(dir / "aligned", data, lod);
  const Mesh whole = readWhole(data);
  const Box3 b = whole.bounds();
  const double cx = 0.5 * (b.min[0] + b.max[0]), cy = 0.5 * (b.min[1] + b.max[1]);
  writeObjTiles(dir / "rotated-in", data / "metadata.xml", retile(whole, 85, b.min[0] - 60, b.min[1] - 60, 10 * M_PI / 180, cx, cy));
  writeObjTiles(dir / "offset-in", data / "metadata.xml", retile(whole, 70, b.min[0] - 23, b.min[1] - 41, 0, cx, cy, true));
  for (const char* c : {"rotated", "offset"}) {
    measure(dir / (std::string(c) + "-recut"), dir / (std::string(c) + "-in"), lod);
    measure(dir / (std::string(c) + "-off"), dir / (std::string(c) + "-in"), lod + "ingest:\n  recut: off\n");
  }
}

// ---- 3D Tiles input re-tiled: production5 as CesiumLab-style b3dm, the Mars set ----------------
//
// Issue 21 item 2 on 3D Tiles from other tilers: the production (or the Mars landform set) read
// as build reads it, re-tiled on an offset or a 10°-rotated grid and written as a 3D Tiles 1.0
// tileset of b3dm leaves (tests/common/tiles3d_writer.h): production5 with every glTF integer
// written as a float (CesiumLab), georeferenced by an ENU-to-ECEF root transform; Mars as JPL
// writes it (tileset tiled in X-Z with +Y as height, gltfUpAxis Z, boxes spanning the whole
// height). Each build is checked against the build of the same input as it is (grid-aligned):
// the re-cut is active, per-level ratios, `citylod cracks`, at least as many levels, `citylod
// check`, and `inspect` and `build` agree on the triangles read.

namespace {

const fs::path kP5 = fs::path(CITYLOD_DATA_DIR) / "cc-osgb-production5";
const fs::path kMars = fs::path(CITYLOD_DATA_DIR) / "mars-jpl-landform-3dtiles";

std::vector<std::pair<std::string, Mesh>> namedTiles(std::vector<std::pair<TileKey, Mesh>> tiles) {
  std::vector<std::pair<std::string, Mesh>> out;
  for (auto& t : tiles) {
    char name[64];
    std::snprintf(name, sizeof name, "Tile_+%03u_+%03u", t.first.x, t.first.y);
    out.emplace_back(name, std::move(t.second));
  }
  return out;
}

/// A production of production5's tiles `tiles` (their folders copied) with its metadata.xml.
fs::path p5Crop(const fs::path& dir, const std::vector<std::string>& tiles) {
  fs::create_directories(dir / "Data");
  fs::copy_file(kP5 / "metadata.xml", dir / "metadata.xml", fs::copy_options::overwrite_existing);
  for (const auto& t : tiles) fs::copy(kP5 / "Data" / t, dir / "Data" / t, fs::copy_options::recursive);
  return dir;
}

/// The Mars subtree under the tile whose content is `uri` as a tileset of its own (its
/// contents copied), as JPL wrote it; the whole set for an empty `uri`.
fs::path marsCrop(const fs::path& dir, const std::string& uri) {
  if (uri.empty()) return kMars / "tileset.json";
  fs::create_directories(dir);
  std::ifstream in(kMars / "tileset.json");
  auto ts = nlohmann::json::parse(in);
  std::function<const nlohmann::json*(const nlohmann::json&)> find = [&](const nlohmann::json& t) -> const nlohmann::json* {
    if (t.contains("content") && t["content"]["uri"] == uri) return &t;
    if (t.contains("children"))
      for (const auto& c : t["children"])
        if (const auto* f = find(c)) return f;
    return nullptr;
  };
  const nlohmann::json* sub = find(ts["root"]);
  EXPECT_NE(sub, nullptr) << uri;
  if (!sub) return {};
  std::function<void(const nlohmann::json&)> copy = [&](const nlohmann::json& t) {
    if (t.contains("content")) {
      const std::string u = t["content"]["uri"];
      fs::copy_file(kMars / u, dir / u, fs::copy_options::overwrite_existing);
    }
    if (t.contains("children"))
      for (const auto& c : t["children"]) copy(c);
  };
  copy(*sub);
  ts["root"] = *sub;
  std::ofstream(dir / "tileset.json") << ts.dump(1);
  return dir / "tileset.json";
}

/// The leaves of a production read as build reads it, one mesh each, dataset frame.
std::vector<Mesh> readLeaves(const fs::path& in, IngestPlan* planOut = nullptr) {
  IngestOptions o;
  o.fillPadding = false;
  const IngestPlan plan = planInput(in.string(), o);
  std::vector<Mesh> out;
  for (const auto& s : plan.sources) {
    IngestResult r = readTile(s, plan, o);
    EXPECT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    out.push_back(std::move(r.mesh));
  }
  if (planOut) *planOut = plan;
  return out;
}

std::uint64_t inspectTriangles(const fs::path& input, const fs::path& log) {
  EXPECT_EQ(run(kBin + " inspect --json '" + input.string() + "' > '" + log.string() + "' 2>/dev/null"), 0);
  std::ifstream in(log);
  const auto j = nlohmann::json::parse(in, nullptr, false);
  EXPECT_FALSE(j.is_discarded()) << log;
  return j.is_discarded() ? 0 : j["ingest"]["triangles"].get<std::uint64_t>();
}

std::uint64_t ingestTriangles(const nlohmann::json& report) {
  for (const auto& s : report["stages"])
    if (s["name"] == "ingest") return s["triangles"].get<std::uint64_t>();
  return 0;
}

std::string ratios(const std::vector<std::uint64_t>& t) {
  std::string s;
  for (std::size_t l = 0; l + 1 < t.size(); ++l) {
    char b[32];
    std::snprintf(b, sizeof b, "%s%.3f", s.empty() ? "" : " ", double(t[l]) / double(t[l + 1]));
    s += b;
  }
  return s;
}

std::string levels(const std::vector<std::uint64_t>& t) {
  std::string s;
  for (auto x : t) s += (s.empty() ? "" : " / ") + std::to_string(x);
  return s;
}

const std::string kP5Lod = "lod:\n  target_ratio: 0.25\n";
const std::string kStitch = "stitch:\n  enabled: true\n";
/// Issue 21's bound at target 0.25: the per-level error bound relaxed (0.005 of the node side
/// holds production5 at 0.41-0.52 of the level below on every layout), small pieces not kept.
const std::string kRelaxedLod = "lod:\n  target_ratio: 0.25\n  max_error_fraction: 0.05\n  keep_pieces_below: 0\n";

/// Per store level (root first): the length (m) of open edges (used by one triangle, vertices
/// welded by exact position) farther than 0.5 m from the node's footprint sides: holes and seams
/// inside nodes, which `citylod cracks` (node sides only) does not see.
std::vector<double> interiorOpenLength(const fs::path& storePath) {
  TileStore::Options so;
  so.path = storePath.string();
  so.readOnly = true;
  auto store = TileStore::open(so);
  auto txn = store->read();
  const auto man = nlohmann::json::parse(*txn.getMeta("manifest"));
  QuadtreeFrame f;
  f.originX = man["frame"]["origin"][0];
  f.originY = man["frame"]["origin"][1];
  f.rootSize = man["frame"]["root_size"];
  f.leafLevel = man["frame"]["leaf_level"];
  std::map<int, double> byLevel;
  for (const auto& n : txn.listNodes()) {
    if (!n.triangles) continue;
    const auto m = txn.getMesh(n.key, false);
    if (!m) continue;
    std::map<Vec3, std::uint32_t> id;
    std::vector<std::uint32_t> w(m->vertexCount());
    for (std::size_t v = 0; v < m->vertexCount(); ++v)
      w[v] = id.emplace(Vec3{m->positions[3 * v], m->positions[3 * v + 1], m->positions[3 * v + 2]}, std::uint32_t(id.size()))
                 .first->second;
    std::map<std::pair<std::uint32_t, std::uint32_t>, int> edges;  // welded edge -> triangles using it
    for (std::size_t t = 0; t < m->triangleCount(); ++t)
      for (int e = 0; e < 3; ++e) {
        const std::uint32_t a = m->indices[3 * t + std::size_t(e)], b = m->indices[3 * t + std::size_t((e + 1) % 3)];
        ++edges[{std::min(w[a], w[b]), std::max(w[a], w[b])}];
      }
    const auto box = recut::cellBox(n.key, f);
    double len = 0;
    std::vector<std::uint32_t> any(id.size());
    for (std::size_t v = 0; v < m->vertexCount(); ++v) any[w[v]] = std::uint32_t(v);
    for (const auto& e : edges) {
      if (e.second != 1) continue;
      const double* p = &m->positions[3 * any[e.first.first]];
      const double* q = &m->positions[3 * any[e.first.second]];
      const double mx = 0.5 * (p[0] + q[0]), my = 0.5 * (p[1] + q[1]);
      if (mx - box[0] < 0.5 || box[2] - mx < 0.5 || my - box[1] < 0.5 || box[3] - my < 0.5) continue;
      len += std::sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) + (p[2] - q[2]) * (p[2] - q[2]));
    }
    byLevel[n.key.level] += len;
  }
  std::vector<double> out;
  for (const auto& l : byLevel) out.push_back(l.second);
  return out;
}

/// Builds `input` in `dir` and checks what every build of a re-tiled 3D Tiles input must give:
/// built (exit 0), `citylod check` ok, `citylod cracks` ok at every level (unless !crackFree: a
/// measurement of the build without the re-cut), inspect's triangles
/// equal to what build's ingest read; with `aligned`: the re-cut active and at least as many
/// levels as the aligned build, and every level at most `maxRatio` of the level below.
BuildFacts buildChecked(const fs::path& dir, const fs::path& input, const std::string& what, const BuildFacts* aligned,
                        double maxRatio, const std::string& extra = kStitch, const std::string& lod = kP5Lod,
                        bool crackFree = true) {
  fs::create_directories(dir);
  const auto t0 = std::chrono::steady_clock::now();
  BuildFacts f = build(dir, input, extra, lod);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::cout << "== " << what << ": triangles per level (root first) " << levels(f.triangles) << "\n   ratios (up) "
            << ratios(f.triangles) << "; output levels " << f.outputLevels << "; " << wall << " s; recut "
            << (f.report.contains("recut") ? f.report["recut"].dump() : "-") << "\n"
            << f.cracks.text;
  {
    std::string over;
    for (std::size_t l = 0; l + 1 < f.triangles.size(); ++l)
      if (double(f.triangles[l]) > 0.35 * double(f.triangles[l + 1])) over += " " + std::to_string(l);
    std::cout << "   issue 21 bound (every level <= 0.35 of the level below): "
              << (over.empty() ? "met" : "not met at level(s)" + over) << "\n";
  }
  {
    std::cout << "   open edges inside nodes (m, root first):";
    for (double l : interiorOpenLength(dir / "out" / ".store")) std::cout << " " << std::lround(l);
    std::cout << "\n";
  }
  if (crackFree) {
    EXPECT_FALSE(f.cracks.diagnostics.hasErrors()) << what << "\n" << f.cracks.text;
  }
  EXPECT_EQ(run(kBin + " check '" + (dir / "out" / "tileset.json").string() + "' > '" + (dir / "check.log").string() +
                "' 2>&1"),
            0)
      << what << ": see " << (dir / "check.log");
  EXPECT_EQ(inspectTriangles(input, dir / "inspect.json"), ingestTriangles(f.report)) << what;
  EXPECT_GT(ingestTriangles(f.report), 0u) << what;
  if (aligned) {
    EXPECT_TRUE(f.report["recut"]["active"].get<bool>()) << what;
    EXPECT_GE(f.triangles.size(), aligned->triangles.size()) << what;
    EXPECT_GE(f.outputLevels, aligned->outputLevels) << what;
    for (std::size_t l = 0; l + 1 < f.triangles.size(); ++l)
      EXPECT_LE(double(f.triangles[l]), maxRatio * double(f.triangles[l + 1])) << what << " level " << l;
  }
  return f;
}

/// The worst parent / child triangle ratio of a build.
double worstRatio(const BuildFacts& f) {
  double w = 0;
  for (std::size_t l = 0; l + 1 < f.triangles.size(); ++l) w = std::max(w, double(f.triangles[l]) / double(f.triangles[l + 1]));
  return w;
}

/// production5's tiles `leaves` (dataset frame, ENU at the SRS origin) re-tiled on a grid of
/// `size` m from (min - off), turned by `angle`, as CesiumLab b3dm: every glTF integer a float,
/// the root transform ENU-to-ECEF at the production's origin.
fs::path p5AsCesiumLab(const fs::path& dir, const Mesh& whole, const Georeference& georef, double size, double offX,
                       double offY, double angle, bool irregular) {
  const Box3 b = whole.bounds();
  const double cx = 0.5 * (b.min[0] + b.max[0]), cy = 0.5 * (b.min[1] + b.max[1]);
  test_support::Tiles3dWriteOptions o;
  o.integersAsFloats = true;
  o.rootTransform = georef.ecefFromLocal;
  return test_support::writeTiles3d(
      dir, namedTiles(retile(whole, size, b.min[0] - offX, b.min[1] - offY, angle, cx, cy, irregular)), o);
}

/// The Mars leaves (dataset frame: Z up) re-tiled likewise and written as JPL landform writes
/// its tileset: tileset frame (x, z, -y) of the dataset frame (+Y height), gltfUpAxis Z, each
/// box spanning the whole height.
fs::path marsRetiled(const fs::path& dir, const Mesh& whole, double size, double offX, double offY, double angle,
                     bool irregular) {
  const Box3 b = whole.bounds();
  const double cx = 0.5 * (b.min[0] + b.max[0]), cy = 0.5 * (b.min[1] + b.max[1]);
  test_support::Tiles3dWriteOptions o;
  o.integersAsFloats = false;
  o.tilesetFromDataset = Mat4{1, 0, 0, 0, 0, 0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1};  // (x, y, z) -> (x, z, -y)
  o.gltfUpAxis = "Z";
  o.fullExtentAxis = 1;
  return test_support::writeTiles3d(
      dir, namedTiles(retile(whole, size, b.min[0] - offX, b.min[1] - offY, angle, cx, cy, irregular)), o);
}

Mesh joined(std::vector<Mesh> leaves) {
  Mesh all;
  for (auto& m : leaves) all.append(std::move(m));
  return all;
}

}  // namespace

// Four production5 tiles re-tiled on a 10°-rotated grid of 85 m and written as CesiumLab b3dm
// (floats for every glTF integer): the tolerated quirk on every leaf, the re-cut active, crack
// free, as many levels as the four tiles as they are, per-level ratios within 0.05 of their worst
// (production5 stops at ~0.42–0.46 of the level below at target 0.25 on any layout, see
// stages/recut/README.md), `citylod check` ok, inspect and build agree.
TEST(Recut, Production5RetiledAsCesiumLabB3dmBuilds) {
  if (!fs::exists(kP5 / "metadata.xml")) GTEST_SKIP() << "no " << kP5;
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "recut" / "p5-b3dm";
  fs::remove_all(dir);
  const fs::path crop = p5Crop(dir / "crop", {"Tile_+000_+013", "Tile_+000_+014", "Tile_+000_+015", "Tile_+000_+016"});
  const BuildFacts aligned = buildChecked(dir / "aligned", crop, "production5 crop as is", nullptr, 0);
  EXPECT_FALSE(aligned.report["recut"]["active"].get<bool>());
  IngestPlan plan;
  const Mesh whole = joined(readLeaves(crop, &plan));
  const fs::path ts = p5AsCesiumLab(dir / "rotated-in", whole, plan.georef, 85, 60, 60, 10 * M_PI / 180, false);
  {
    std::ifstream in(fs::directory_iterator(dir / "rotated-in" / "Data")->path() /
                     (fs::directory_iterator(dir / "rotated-in" / "Data")->path().filename().string() + ".b3dm"));
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    for (const char* s : {"\"index\":0.0", "\"texCoord\":0.0", "\"componentType\":5123.0", "\"componentType\":5126.0"})
      EXPECT_NE(bytes.find(s), std::string::npos) << s;
  }
  // The bound: the cells of a 3D Tiles input are placed by the leaves' bounds, not where the
  // aligned build's are, and their layout moves the ratios by a few hundredths (README).
  const BuildFacts r = buildChecked(dir / "rotated", ts, "production5 crop, rotated 10°, CesiumLab b3dm", &aligned,
                                    worstRatio(aligned) + 0.05);
  // Every level at most 0.35 of the level below with the error bound relaxed (kRelaxedLod),
  // crack free: the sides with no node across them are simplified freely (the root's, the
  // strip's outline), the others stay locked.
  buildChecked(dir / "relaxed", ts, "production5 crop, rotated 10°, CesiumLab b3dm, relaxed bound", &aligned, 0.35,
               kStitch, kRelaxedLod);
  std::size_t leaves = 0;
  for (const auto& e : fs::directory_iterator(dir / "rotated-in" / "Data")) leaves += e.is_directory();
  EXPECT_EQ(r.report["tolerated"].value("integer_as_float", std::size_t(0)), leaves) << r.report["tolerated"].dump();
  EXPECT_EQ(r.report["georeference"]["source"], "tileset") << r.report["georeference"].dump();
  // lod.target_ratio as a list counts from the tree's leaves, the cells: the re-cut cuts coarser
  // than the frame the 3D Tiles reader placed the leaves in (it goes deeper until every leaf has
  // a cell of its own), which once gave the cells' parents the ratio of the level above.
  fs::create_directories(dir / "list");
  const BuildFacts list = build(dir / "list", ts, kStitch, "lod:\n  target_ratio: [0.8, 0.25]\n");
  ASSERT_GE(list.triangles.size(), 3u);
  const std::size_t n = list.triangles.size();
  EXPECT_GT(double(list.triangles[n - 2]) / double(list.triangles[n - 1]), 0.7) << levels(list.triangles);
  EXPECT_LT(double(list.triangles[n - 3]) / double(list.triangles[n - 2]), 0.6) << levels(list.triangles);
}

// A quarter of the Mars set (the subtree of 1.b3dm: 61 leaves at depths 3 and 4 of the set)
// re-tiled on an offset grid of 17 m (every other row in 34 m tiles) and on a 10°-rotated grid of
// 21 m, written as JPL writes it: re-cut, crack free, at least as many levels as the subtree as
// it is, per-level ratios within 0.06 of its worst (Mars as it is stops at 0.43–0.54 of the level
// below at target 0.25 with the cell weld, the per-level error bound: stages/recut/README.md; the
// re-tiled sets at 0.49–0.59: their cut leaves start with 30% more triangles), check, inspect.
TEST(Recut, MarsRetiledAsB3dmBuilds) {
  if (!fs::exists(kMars / "tileset.json")) GTEST_SKIP() << "no " << kMars;
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "recut" / "mars-b3dm";
  fs::remove_all(dir);
  const fs::path crop = marsCrop(dir / "crop", "1.b3dm");
  const BuildFacts asIs = buildChecked(dir / "as-is", crop, "Mars subtree 1 as is", nullptr, 0);
  const Mesh whole = joined(readLeaves(crop));
  const fs::path ts = marsRetiled(dir / "offset-in", whole, 17, 5, 7, 0, true);
  const double bound = worstRatio(asIs) + 0.06;
  buildChecked(dir / "offset", ts, "Mars subtree 1, offset irregular 17 m b3dm", &asIs, bound);
  const fs::path rot = marsRetiled(dir / "rotated-in", whole, 21, 9, 9, 10 * M_PI / 180, false);
  buildChecked(dir / "rotated", rot, "Mars subtree 1, rotated 10° 21 m b3dm", &asIs, bound);
  // Rough terrain: with the error bound relaxed (kRelaxedLod) the locked node sides still hold the
  // levels above the cells' parents; lod.simplify_borders decimates the sides the same way on
  // both nodes: crack free, every level at most 0.35 of the one below, issue 21's bound (measured
  // 0.250, 0.247, 0.236 since the aspect check's ring rule; before it the crop's root stalled at
  // 0.83, every collapse left failing the aspect check next to the re-cut's slivers). With the
  // merge pass on (whole levels with simplify_borders; max_ratio 0.6, the config of issue 21 that
  // also drops the offset OBJ grid's stalled root): still crack free.
  const BuildFacts sb = buildChecked(dir / "rotated-borders", rot, "Mars subtree 1, rotated, relaxed, simplify_borders",
                                     &asIs, 1.0, kStitch, kRelaxedLod + "  simplify_borders: true\nmerge:\n  max_ratio: 0.6\n");
  EXPECT_EQ(sb.report["merge"]["whole_levels"], true) << sb.report["merge"].dump();
  ASSERT_GE(sb.triangles.size(), 3u);
  for (std::size_t l = 0; l + 1 < sb.triangles.size(); ++l)
    EXPECT_LE(double(sb.triangles[l]), 0.35 * double(sb.triangles[l + 1])) << "level " << l << ": " << levels(sb.triangles);
  EXPECT_GT(sb.report["simplify_borders"]["removed"].get<std::uint64_t>(), 1000u) << sb.report["simplify_borders"].dump();
}

// A measurement, not part of the suite (minutes): the whole of production5 re-tiled on the
// rotated and the irregular offset grid as CesiumLab b3dm, and the whole Mars set re-tiled on
// an offset and a rotated grid as JPL b3dm, each against the build of the input as it is.
// Run: build/bin/test_recut --gtest_also_run_disabled_tests --gtest_filter='*MeasureTiles3dRetiled*'
// (RECUT_MEASURE_DIR, default /tmp/recut-b3dm; RECUT_MEASURE_ONLY=p5|mars for one set;
// RECUT_MEASURE_LOD: the lod section instead of target_ratio 0.25, one line as YAML flow).
TEST(Recut, DISABLED_MeasureTiles3dRetiled) {
  const fs::path dir = fs::path(std::getenv("RECUT_MEASURE_DIR") ? std::getenv("RECUT_MEASURE_DIR") : "/tmp/recut-b3dm");
  const std::string only = std::getenv("RECUT_MEASURE_ONLY") ? std::getenv("RECUT_MEASURE_ONLY") : "";
  const std::string lodSection =
      std::getenv("RECUT_MEASURE_LOD") ? std::string(std::getenv("RECUT_MEASURE_LOD")) + "\n" : kP5Lod;
  fs::remove_all(dir);
  if (only != "mars" && fs::exists(kP5 / "metadata.xml")) {
    const BuildFacts aligned = buildChecked(dir / "p5-aligned", kP5, "production5 as is", nullptr, 0, kStitch, lodSection);
    IngestPlan plan;
    const Mesh whole = joined(readLeaves(kP5, &plan));
    const double bound = 1.0;  // measured, not asserted: the figures go to stages/recut/README.md
    buildChecked(dir / "p5-rotated", p5AsCesiumLab(dir / "p5-rotated-in", whole, plan.georef, 85, 60, 60, 10 * M_PI / 180, false),
                 "production5 rotated 10° 85 m, CesiumLab b3dm", &aligned, bound, kStitch, lodSection);
    {  // the same tiles as OBJ (the OBJ measurement above, with this binary)
      const Box3 b = whole.bounds();
      writeObjTiles(dir / "p5-rotated-obj-in", kP5 / "metadata.xml",
                    retile(whole, 85, b.min[0] - 60, b.min[1] - 60, 10 * M_PI / 180, 0.5 * (b.min[0] + b.max[0]),
                           0.5 * (b.min[1] + b.max[1])));
      buildChecked(dir / "p5-rotated-obj", dir / "p5-rotated-obj-in", "production5 rotated 10° 85 m, the same tiles as OBJ",
                   &aligned, bound, kStitch, lodSection);
    }
    buildChecked(dir / "p5-offset", p5AsCesiumLab(dir / "p5-offset-in", whole, plan.georef, 70, 23, 41, 0, true),
                 "production5 irregular offset 70 m, CesiumLab b3dm", &aligned, bound, kStitch, lodSection);
    buildChecked(dir / "p5-rotated-off", dir / "p5-rotated-in" / "tileset.json", "production5 rotated, recut off",
                 nullptr, 0, kStitch + "ingest:\n  recut: off\n", kP5Lod, false);
  }
  if (only != "p5" && fs::exists(kMars / "tileset.json")) {
    const BuildFacts asIs = buildChecked(dir / "mars-as-is", kMars / "tileset.json", "Mars as is", nullptr, 0, kStitch, lodSection);
    const Mesh whole = joined(readLeaves(kMars / "tileset.json"));
    const double bound = 1.0;  // measured, not asserted
    buildChecked(dir / "mars-offset", marsRetiled(dir / "mars-offset-in", whole, 17, 5, 7, 0, true),
                 "Mars irregular offset 17 m b3dm", &asIs, bound, kStitch, lodSection);
    buildChecked(dir / "mars-rotated", marsRetiled(dir / "mars-rotated-in", whole, 21, 9, 9, 10 * M_PI / 180, false),
                 "Mars rotated 10° 21 m b3dm", &asIs, bound, kStitch, lodSection);
    buildChecked(dir / "mars-rotated-off", dir / "mars-rotated-in" / "tileset.json", "Mars rotated, recut off", nullptr,
                 0, kStitch + "ingest:\n  recut: off\n", kP5Lod, false);
  }
}
