// Face culling of OSGB input (issue 19, "draw what the source draws"): OSG draws both sides of
// a face unless GL_CULL_FACE is on in the state sets above it, so a tile is double-sided unless
// every drawn geometry culls; CullFace FRONT shows the back faces (the winding is turned so
// that a single-sided material shows the same faces); FRONT_AND_BACK draws nothing.
#include <gtest/gtest.h>
#include <osg/CullFace>
#include <osg/Geode>
#include <osg/Geometry>
#include <osg/PagedLOD>
#include <osgDB/WriteFile>

#include <filesystem>

#include "stages/ingest/osgb/osgb_file.h"

namespace fs = std::filesystem;
using namespace citylod;

namespace {

const fs::path kDir = fs::path(CITYLOD_TEST_TMP) / "osgb_sidedness";

/// A wall of `n` triangles in the plane y = `y`, wound clockwise seen from +y (inwards, as
/// ContextCapture's façades partly are).
osg::ref_ptr<osg::Geometry> wall(int n, float y) {
  osg::ref_ptr<osg::Geometry> g = new osg::Geometry;
  osg::ref_ptr<osg::Vec3Array> v = new osg::Vec3Array;
  for (int i = 0; i < n; ++i) {
    v->push_back({float(i), y, 0});
    v->push_back({float(i), y, 1});
    v->push_back({float(i) + 1, y, 0});
  }
  g->setVertexArray(v);
  g->addPrimitiveSet(new osg::DrawArrays(GL_TRIANGLES, 0, GLsizei(v->size())));
  return g;
}

void cull(osg::StateSet* ss, osg::CullFace::Mode face, unsigned value = osg::StateAttribute::ON) {
  ss->setAttributeAndModes(new osg::CullFace(face), value);
}

osgb::FileContent writeAndRead(osg::Node& root, const std::string& name, Diagnostics* diagOut = nullptr) {
  fs::create_directories(kDir);
  const fs::path file = kDir / (name + ".osgb");
  EXPECT_TRUE(osgDB::writeNodeFile(root, file.string()));
  osgb::FileContent out;
  Diagnostics diag;
  EXPECT_TRUE(osgb::readFile(file.string(), out, diag)) << diag.summary();
  if (diagOut) *diagOut = diag;
  return out;
}

osg::ref_ptr<osg::PagedLOD> tile(osg::Geode* geode) {
  osg::ref_ptr<osg::PagedLOD> lod = new osg::PagedLOD;
  lod->addChild(geode, 0, 1e30f);
  lod->setCenterMode(osg::LOD::USER_DEFINED_CENTER);
  lod->setCenter({0, 0, 0});
  lod->setRadius(10);
  return lod;
}

}  // namespace

TEST(OsgbSidedness, NoCullFaceIsDoubleSidedAsOsgDrawsIt) {
  osg::ref_ptr<osg::Geode> geode = new osg::Geode;
  geode->addDrawable(wall(3, 0));
  const auto c = writeAndRead(*tile(geode), "plain");
  EXPECT_EQ(c.mesh.triangleCount(), 3u);
  EXPECT_TRUE(c.mesh.doubleSided);
}

TEST(OsgbSidedness, CullFaceOnAGeodeOrAGeometryMakesItSingleSided) {
  osg::ref_ptr<osg::Geode> geode = new osg::Geode;
  geode->addDrawable(wall(2, 0));
  cull(geode->getOrCreateStateSet(), osg::CullFace::BACK);
  EXPECT_FALSE(writeAndRead(*tile(geode), "geode").mesh.doubleSided);

  osg::ref_ptr<osg::Geode> g2 = new osg::Geode;
  osg::ref_ptr<osg::Geometry> w = wall(2, 0);
  cull(w->getOrCreateStateSet(), osg::CullFace::BACK);
  g2->addDrawable(w);
  EXPECT_FALSE(writeAndRead(*tile(g2), "geometry").mesh.doubleSided);

  // The mode alone (no CullFace attribute) culls the back faces, as in GL.
  osg::ref_ptr<osg::Geode> g3 = new osg::Geode;
  g3->addDrawable(wall(2, 0));
  g3->getOrCreateStateSet()->setMode(GL_CULL_FACE, osg::StateAttribute::ON);
  EXPECT_FALSE(writeAndRead(*tile(g3), "mode").mesh.doubleSided);
}

TEST(OsgbSidedness, ChildOffAndParentOverrideFollowOsgsStateStack) {
  // A child's OFF wins over the parent's ON ...
  osg::ref_ptr<osg::Geode> geode = new osg::Geode;
  osg::ref_ptr<osg::Geometry> w = wall(2, 0);
  w->getOrCreateStateSet()->setMode(GL_CULL_FACE, osg::StateAttribute::OFF);
  geode->addDrawable(w);
  osg::ref_ptr<osg::PagedLOD> lod = tile(geode);
  cull(lod->getOrCreateStateSet(), osg::CullFace::BACK);
  EXPECT_TRUE(writeAndRead(*lod, "child_off").mesh.doubleSided);

  // ... unless the parent set it with OVERRIDE (and the child is not PROTECTED).
  osg::ref_ptr<osg::Geode> g2 = new osg::Geode;
  osg::ref_ptr<osg::Geometry> w2 = wall(2, 0);
  w2->getOrCreateStateSet()->setMode(GL_CULL_FACE, osg::StateAttribute::OFF);
  g2->addDrawable(w2);
  osg::ref_ptr<osg::PagedLOD> lod2 = tile(g2);
  cull(lod2->getOrCreateStateSet(), osg::CullFace::BACK, osg::StateAttribute::ON | osg::StateAttribute::OVERRIDE);
  EXPECT_FALSE(writeAndRead(*lod2, "parent_override").mesh.doubleSided);

  osg::ref_ptr<osg::Geode> g3 = new osg::Geode;
  osg::ref_ptr<osg::Geometry> w3 = wall(2, 0);
  w3->getOrCreateStateSet()->setMode(GL_CULL_FACE, osg::StateAttribute::OFF | osg::StateAttribute::PROTECTED);
  g3->addDrawable(w3);
  osg::ref_ptr<osg::PagedLOD> lod3 = tile(g3);
  cull(lod3->getOrCreateStateSet(), osg::CullFace::BACK, osg::StateAttribute::ON | osg::StateAttribute::OVERRIDE);
  EXPECT_TRUE(writeAndRead(*lod3, "child_protected").mesh.doubleSided);
}

TEST(OsgbSidedness, MixedGeometriesDrawBothSidesFrontCullingTurnsTheWinding) {
  osg::ref_ptr<osg::Geode> geode = new osg::Geode;
  osg::ref_ptr<osg::Geometry> culled = wall(2, 0);
  cull(culled->getOrCreateStateSet(), osg::CullFace::BACK);
  geode->addDrawable(culled);
  geode->addDrawable(wall(2, 5));
  EXPECT_TRUE(writeAndRead(*tile(geode), "mixed").mesh.doubleSided) << "culling the rest would hide faces OSG shows";

  osg::ref_ptr<osg::Geode> front = new osg::Geode;
  front->addDrawable(wall(1, 0));
  cull(front->getOrCreateStateSet(), osg::CullFace::FRONT);
  const auto f = writeAndRead(*tile(front), "front");
  EXPECT_FALSE(f.mesh.doubleSided);
  ASSERT_EQ(f.mesh.triangleCount(), 1u);
  // Written (0, 1, 2): the back face is what OSG shows, so it becomes the front face.
  EXPECT_EQ(f.mesh.indices, (std::vector<std::uint32_t>{0, 2, 1}));

  osg::ref_ptr<osg::Geode> none = new osg::Geode;
  osg::ref_ptr<osg::Geometry> hidden = wall(2, 0);
  cull(hidden->getOrCreateStateSet(), osg::CullFace::FRONT_AND_BACK);
  none->addDrawable(hidden);
  none->addDrawable(wall(1, 5));
  Diagnostics diag;
  const auto n = writeAndRead(*tile(none), "front_and_back", &diag);
  EXPECT_EQ(n.mesh.triangleCount(), 1u) << "OSG draws nothing of a FRONT_AND_BACK geometry";
  EXPECT_NE(diag.summary().find("FRONT_AND_BACK"), std::string::npos) << diag.summary();
}
