#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "engine/core/tile_key.h"

using citylod::TileKey;

TEST(TileKey, EncodeDecodeRoundTrip) {
  std::mt19937 rng(3);
  for (int i = 0; i < 1000; ++i) {
    TileKey k;
    k.level = std::uint8_t(rng() % (TileKey::kMaxLevel + 1));
    const std::uint32_t mask = k.level == 0 ? 0 : ((1u << k.level) - 1);
    k.x = std::uint32_t(rng()) & mask;
    k.y = std::uint32_t(rng()) & mask;
    const auto e = k.encode();
    EXPECT_EQ(TileKey::decode(e.data()), k) << "level " << int(k.level) << " x " << k.x << " y " << k.y;
  }
}

TEST(TileKey, ParentSortsRightBeforeItsSubtree) {
  // Depth-first pre-order: root, child 0, its children..., child 1, ...
  const TileKey root{0, 0, 0};
  const TileKey c0 = root.child(0), c1 = root.child(1), c3 = root.child(3);
  const TileKey g00 = c0.child(0), g03 = c0.child(3), g10 = c1.child(0);
  std::vector<TileKey> keys{g10, c3, g03, root, c1, g00, c0};
  std::sort(keys.begin(), keys.end(), citylod::depthFirstLess);
  const std::vector<TileKey> want{root, c0, g00, g03, c1, g10, c3};
  EXPECT_EQ(keys, want);
}

TEST(TileKey, SubtreeIsContiguous) {
  // Every descendant of n sorts after n and before n's next sibling.
  const TileKey n{2, 1, 2};
  std::mt19937 rng(5);
  for (int i = 0; i < 200; ++i) {
    TileKey d = n;
    const int depth = 1 + int(rng() % 6);
    for (int j = 0; j < depth; ++j) d = d.child(int(rng() % 4));
    EXPECT_TRUE(citylod::depthFirstLess(n, d));
    const TileKey next{2, n.x + 1, n.y};  // a node outside n's subtree with a larger Morton code
    if (next.morton() > n.morton()) {
      EXPECT_TRUE(citylod::depthFirstLess(d, next)) << d.name();
    }
  }
}

TEST(TileKey, ParentChildAreInverse) {
  const TileKey k{5, 13, 22};
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(k.child(i).parent(), k);
    EXPECT_EQ(k.child(i).childIndex(), i);
  }
  EXPECT_EQ(k.name(), "L5_13_22");
}
