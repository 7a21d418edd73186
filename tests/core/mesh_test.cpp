#include <gtest/gtest.h>

#include <cmath>

#include "engine/core/mesh.h"

using namespace citylod;

namespace {
// One textured triangle.
Mesh tri(double dx, std::uint8_t fill) {
  Mesh m;
  m.positions = {dx, 0, 0, dx + 1, 0, 0, dx, 1, 0};
  m.uvs = {0, 0, 1, 0, 0, 1};
  m.indices = {0, 1, 2};
  m.faceTexture = {0};
  Texture t;
  t.format = ImageFormat::Jpeg;
  t.bytes = {0xFF, 0xD8, 0xFF, fill};
  m.textures.push_back(t);
  return m;
}
}  // namespace

TEST(Mesh, AppendOffsetsIndicesAndTextureIds) {
  Mesh a = tri(0, 1), b = tri(5, 2);
  a.append(std::move(b));
  EXPECT_EQ(a.vertexCount(), 6u);
  ASSERT_EQ(a.indices.size(), 6u);
  EXPECT_EQ(a.indices[3], 3u);
  EXPECT_EQ(a.faceTexture[1], 1u);
  ASSERT_EQ(a.textures.size(), 2u);
  EXPECT_EQ(a.textures[1].bytes[3], 2);
  EXPECT_EQ(a.validate(), "");
  EXPECT_DOUBLE_EQ(a.bounds().max[0], 6.0);
}

TEST(Mesh, ValidateFindsBrokenInvariants) {
  Mesh m = tri(0, 1);
  m.indices[2] = 7;
  EXPECT_NE(m.validate().find("out of range"), std::string::npos);
  m = tri(0, 1);
  m.positions[4] = std::nan("");
  EXPECT_NE(m.validate().find("non-finite"), std::string::npos);
  m = tri(0, 1);
  m.faceTexture[0] = 3;
  EXPECT_NE(m.validate().find("texture id"), std::string::npos);
}

TEST(Mesh, SniffsImageFormats) {
  const std::uint8_t jpg[] = {0xFF, 0xD8, 0xFF, 0xE0};
  const std::uint8_t png[] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  const std::uint8_t junk[] = {1, 2, 3, 4};
  EXPECT_EQ(sniffImageFormat(jpg, 4), ImageFormat::Jpeg);
  EXPECT_EQ(sniffImageFormat(png, 8), ImageFormat::Png);
  EXPECT_EQ(sniffImageFormat(junk, 4), ImageFormat::Unknown);
}
