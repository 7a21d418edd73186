#include <gtest/gtest.h>

#include "stages/ingest/tile_grid.h"

#include <set>

using namespace citylod;

TEST(TileGrid, ParsesContextCaptureNames) {
  int x = 0, y = 0;
  ASSERT_TRUE(parseTileGridName("Tile_+000_+012", x, y));
  EXPECT_EQ(x, 0);
  EXPECT_EQ(y, 12);
  ASSERT_TRUE(parseTileGridName("Tile_-003_+004_L19_0uuu.osgb", x, y));
  EXPECT_EQ(x, -3);
  EXPECT_EQ(y, 4);
  EXPECT_FALSE(parseTileGridName("Block_1", x, y));
}

TEST(TileGrid, StripOfSixTilesGetsCutPlanesOnFootprints) {
  // Like production5: a 1x6 strip of 100 m tiles, rows 12..17, y = 1200..1800.
  std::vector<GridTile> tiles;
  for (int r = 12; r <= 17; ++r) {
    GridTile t;
    t.ix = 0;
    t.iy = r;
    const double lo[3] = {0.4, r * 100.0 + 0.2, -3}, hi[3] = {99.7, r * 100.0 + 99.9, 50};
    t.bounds.extend(lo);
    t.bounds.extend(hi);
    tiles.push_back(t);
  }
  std::vector<TileKey> keys;
  const QuadtreeFrame f = placeGridTiles(tiles, keys);
  EXPECT_EQ(f.leafLevel, 3);  // 6 rows need 8
  EXPECT_DOUBLE_EQ(f.nodeSize(3), 100.0);
  ASSERT_EQ(keys.size(), 6u);
  for (std::size_t i = 0; i < keys.size(); ++i) {
    const auto fp = f.footprint(keys[i]);
    EXPECT_DOUBLE_EQ(fp[0], 0.0) << i;
    EXPECT_DOUBLE_EQ(fp[1], 1200.0 + 100.0 * double(i)) << i;
    EXPECT_DOUBLE_EQ(fp[3], 1300.0 + 100.0 * double(i)) << i;
  }
}

TEST(TileGrid, BoundedTilesGetDistinctLeaves) {
  std::vector<Box3> boxes;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 3; ++j) {
      Box3 b;
      const double lo[3] = {i * 10.0, j * 10.0, 0}, hi[3] = {i * 10.0 + 10, j * 10.0 + 10, 1};
      b.extend(lo);
      b.extend(hi);
      boxes.push_back(b);
    }
  std::vector<TileKey> keys;
  placeBoundedTiles(boxes, keys);
  std::set<TileKey> unique(keys.begin(), keys.end());
  EXPECT_EQ(unique.size(), boxes.size());
}
