// Shared builders and bit-exact comparisons for the storage tests.
#pragma once

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "engine/core/mesh.h"
#include "engine/core/node.h"
#include "storage/tile_store.h"

namespace citylod::test {

/// Bits of a double: two doubles are bit-equal iff these are.
inline std::uint64_t bits(double v) { return std::bit_cast<std::uint64_t>(v); }

template <class T>
bool bitEqual(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

inline bool bitEqual(const Box3& a, const Box3& b) {
  for (int i = 0; i < 3; ++i)
    if (bits(a.min[i]) != bits(b.min[i]) || bits(a.max[i]) != bits(b.max[i])) return false;
  return true;
}

inline void expectSameNode(const NodeInfo& a, const NodeInfo& b) {
  EXPECT_EQ(a.key, b.key) << "key";
  EXPECT_EQ(bits(a.geometricError), bits(b.geometricError)) << "geometricError bits";
  EXPECT_TRUE(bitEqual(a.contentBounds, b.contentBounds)) << "contentBounds bits";
  EXPECT_TRUE(bitEqual(a.subtreeBounds, b.subtreeBounds)) << "subtreeBounds bits";
  EXPECT_EQ(a.triangles, b.triangles);
  EXPECT_EQ(a.sourceTriangles, b.sourceTriangles);
  EXPECT_EQ(a.textureCount, b.textureCount);
  EXPECT_EQ(a.texels, b.texels);
  EXPECT_EQ(a.childMask, b.childMask);
  EXPECT_EQ(a.source, b.source);
}

inline void expectSameTextureMeta(const Texture& a, const Texture& b) {
  EXPECT_EQ(a.format, b.format);
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  EXPECT_EQ(a.channels, b.channels);
}

/// Geometry bit-equal; textures compared including bytes when `withBytes`, else their
/// metadata only and their bytes must be empty.
inline void expectSameMesh(const Mesh& want, const Mesh& got, bool withBytes = true) {
  EXPECT_TRUE(bitEqual(want.positions, got.positions)) << "positions bits";
  EXPECT_TRUE(bitEqual(want.uvs, got.uvs)) << "uvs bits";
  EXPECT_EQ(want.indices, got.indices);
  EXPECT_EQ(want.faceTexture, got.faceTexture);
  EXPECT_EQ(want.faceChart, got.faceChart);
  ASSERT_EQ(want.textures.size(), got.textures.size());
  for (std::size_t i = 0; i < want.textures.size(); ++i) {
    expectSameTextureMeta(want.textures[i], got.textures[i]);
    if (withBytes)
      EXPECT_EQ(want.textures[i].bytes, got.textures[i].bytes) << "texture " << i;
    else
      EXPECT_TRUE(got.textures[i].bytes.empty()) << "texture " << i << " bytes should not be loaded";
  }
}

inline Texture makeTexture(std::mt19937_64& rng, std::size_t bytes, ImageFormat format = ImageFormat::Jpeg) {
  Texture t;
  t.format = format;
  t.width = std::uint32_t(16 + rng() % 4096);
  t.height = std::uint32_t(16 + rng() % 4096);
  t.channels = std::uint8_t(rng() % 2 ? 3 : 4);
  t.bytes.resize(bytes);
  for (auto& b : t.bytes) b = std::uint8_t(rng());
  if (bytes >= 3) t.bytes[0] = 0xFF, t.bytes[1] = 0xD8, t.bytes[2] = 0xFF;
  return t;
}

/// A mesh with awkward doubles (large absolute coordinates with full mantissas, -0, subnormals),
/// uvs, kNoTexture faces and chart ids.
inline Mesh makeMesh(std::mt19937_64& rng, std::size_t triangles, std::size_t textures,
                     std::size_t textureBytes = 300) {
  Mesh m;
  const std::size_t nv = triangles + 2;
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  for (std::size_t i = 0; i < nv; ++i) {
    m.positions.push_back(4.5e6 + d(rng) * 1e3);
    m.positions.push_back(d(rng) * 1e-300);
    m.positions.push_back(i % 7 == 0 ? -0.0 : d(rng) * 123.456789);
    m.uvs.push_back(float(d(rng)));
    m.uvs.push_back(i % 5 == 0 ? 1e-40f : float(d(rng) + 1.0));
  }
  m.positions[1] = 4.9e-324;  // smallest subnormal
  for (std::size_t t = 0; t < triangles; ++t) {
    m.indices.push_back(std::uint32_t(t));
    m.indices.push_back(std::uint32_t(t + 1));
    m.indices.push_back(std::uint32_t(t + 2));
    m.faceTexture.push_back(textures && t % 4 ? std::uint32_t(t % textures) : kNoTexture);
    m.faceChart.push_back(std::uint32_t(rng() % 1000));
  }
  for (std::size_t i = 0; i < textures; ++i) m.textures.push_back(makeTexture(rng, textureBytes + i));
  return m;
}

inline NodeInfo makeNode(const TileKey& key, const Mesh& mesh, std::string source = "Tile_+000_+001") {
  NodeInfo n;
  n.key = key;
  n.geometricError = 0.1 * (TileKey::kMaxLevel - key.level) + 1e-17;
  n.contentBounds = mesh.bounds();
  n.subtreeBounds = n.contentBounds;  // an empty Box3 when the mesh is empty: max/lowest doubles
  n.triangles = mesh.triangleCount();
  n.sourceTriangles = 3 * mesh.triangleCount() + 0x100000000ull;
  n.textureCount = std::uint32_t(mesh.textures.size());
  n.texels = 0;
  for (const Texture& t : mesh.textures) n.texels += std::uint64_t(t.width) * t.height;
  n.childMask = std::uint8_t(0b1010);
  n.source = std::move(source);
  return n;
}

/// A fresh, empty scratch folder for the running test.
inline std::string scratchDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::filesystem::path p = std::filesystem::path(CITYLOD_TEST_TMP) / "storage" /
                            (std::string(info->test_suite_name()) + "." + info->name());
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p.parent_path());
  return p.string();
}

/// Every node of a full quadtree down to `depth`, in depth-first pre-order (children 0..3).
inline void preOrder(const TileKey& k, int depth, std::vector<TileKey>& out) {
  out.push_back(k);
  if (k.level < depth)
    for (int i = 0; i < 4; ++i) preOrder(k.child(i), depth, out);
}

}  // namespace citylod::test
