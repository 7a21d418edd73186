// Subtree jobs (engine/jobs.h): the cut, the balance, the manifest and the Slurm scripts.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>

#include "engine/colour_phase.h"
#include "engine/jobs.h"
#include "engine/stitch_phase.h"

namespace fs = std::filesystem;
using namespace citylod;
using namespace citylod::jobs;

namespace {

/// A plan with one tile per (level, x, y, bytes).
IngestPlan makePlan(const std::vector<std::tuple<int, unsigned, unsigned, std::uint64_t>>& tiles) {
  IngestPlan p;
  p.format = "osgb";
  for (const auto& [l, x, y, b] : tiles) {
    SourceRecord s;
    s.key = TileKey{std::uint8_t(l), x, y};
    s.name = "T_" + s.key.name();
    s.inputBytes = b;
    p.sources.push_back(s);
    p.frame.leafLevel = std::max(p.frame.leafLevel, l);
  }
  return p;
}

/// production5's layout: six leaves (0, 0..5) at level 3.
IngestPlan strip6() {
  return makePlan({{3, 0, 0, 50}, {3, 0, 1, 60}, {3, 0, 2, 55}, {3, 0, 3, 56}, {3, 0, 4, 52}, {3, 0, 5, 54}});
}

std::uint64_t load(const std::vector<Subtree>& job) {
  std::uint64_t b = 0;
  for (const auto& s : job) b += s.inputBytes;
  return b;
}

}  // namespace

TEST(Jobs, CutGroupsTilesUnderTheirAncestorAtTheLevel) {
  const IngestPlan p = strip6();
  EXPECT_EQ(cutAt(p, 0).subtrees.size(), 1u);
  EXPECT_EQ(cutAt(p, 1).subtrees.size(), 2u);
  const Cut c = cutAt(p, 2);
  ASSERT_EQ(c.subtrees.size(), 3u);
  EXPECT_EQ(c.subtrees[0].root, (TileKey{2, 0, 0}));
  EXPECT_EQ(c.subtrees[0].tiles, (std::vector<std::string>{"T_L3_0_0", "T_L3_0_1"}));
  EXPECT_EQ(c.subtrees[0].inputBytes, 110u);
  EXPECT_EQ(c.subtrees[2].root, (TileKey{2, 0, 2}));
  EXPECT_EQ(cutAt(p, 3).subtrees.size(), 6u);
}

TEST(Jobs, TileAboveTheCutIsItsOwnSubtree) {
  // A leaf at level 1 next to deeper leaves: cut at level 2 it stays a root of its own.
  const IngestPlan p = makePlan({{1, 1, 1, 10}, {3, 0, 0, 5}, {3, 1, 0, 5}, {3, 2, 2, 5}});
  const Cut c = cutAt(p, 2);
  std::set<TileKey> roots;
  for (const auto& s : c.subtrees) roots.insert(s.root);
  EXPECT_EQ(roots, (std::set<TileKey>{{1, 1, 1}, {2, 0, 0}, {2, 1, 1}}));
}

TEST(Jobs, ChoosesTheCutWithTheSmallestEstimatedMakespan) {
  const IngestPlan p = strip6();  // 327 bytes, leaves at level 3
  // Cost per byte: ingest 0.2; the levels 2, 1, 0 cost 1, 0.25, 0.0625 of the leaves' bytes.
  const CutEstimate e2 = estimateCut(p, 2, 3, {});
  EXPECT_NEAR(e2.single, 327 * (0.2 + 1 + 0.25 + 0.0625), 1e-9);
  EXPECT_NEAR(e2.merge, 327 * (0.25 + 0.0625), 1e-9);  // levels 1 and 0
  EXPECT_NEAR(e2.largestJob, 111 * 1.2, 1e-9);         // L2_0_1: 55 + 56 bytes
  EXPECT_EQ(chooseCutLevel(p, 1), 0);  // one job: the whole tree (no merge work)
  // Two jobs: level 1 (221 | 106 bytes, merge only the root) beats level 2 (216 | 111, merge
  // two levels) and the leaves (balanced, but every lod level left to the merge).
  EXPECT_EQ(chooseCutLevel(p, 2), 1);
  EXPECT_EQ(chooseCutLevel(p, 3), 2);
  EXPECT_EQ(chooseCutLevel(p, 4), 3);  // only the leaves have 4 subtrees
  EXPECT_EQ(chooseCutLevel(p, 6), 3);
  EXPECT_THROW(chooseCutLevel(p, 7), JobsError);
  // Without lod only ingest counts: the best balance (the leaves) wins for two jobs.
  CostModel noLod;
  noLod.lod = false;
  EXPECT_EQ(chooseCutLevel(p, 2, noLod), 3);
  // Level 1 of this one is 1000 vs 20 bytes: two jobs need the deeper cut.
  const IngestPlan q = makePlan({{2, 0, 0, 500}, {2, 1, 0, 500}, {2, 2, 0, 10}, {2, 3, 0, 10}});
  EXPECT_EQ(cutAt(q, 1).subtrees.size(), 2u);
  EXPECT_EQ(chooseCutLevel(q, 2), 2);
}

TEST(Jobs, AssignsLargestFirstToTheLeastLoadedJob) {
  std::vector<Subtree> s(5);
  const std::uint64_t bytes[5] = {70, 40, 30, 30, 20};
  for (unsigned i = 0; i < 5; ++i) {
    s[i].root = TileKey{3, 0, i};
    s[i].inputBytes = bytes[i];
  }
  const auto jobs = assignJobs(s, 2);
  ASSERT_EQ(jobs.size(), 2u);
  // 70 -> A; 40 -> B; 30 -> B (70); 30 -> A (100) or B: A=70 vs B=70: the lower id, A; 20 -> B.
  EXPECT_EQ(load(jobs[0]) + load(jobs[1]), 190u);
  EXPECT_LE(std::max(load(jobs[0]), load(jobs[1])), 100u);
  // Every subtree exactly once; roots depth-first within a job.
  std::set<TileKey> seen;
  for (const auto& j : jobs) {
    for (std::size_t i = 0; i < j.size(); ++i) {
      EXPECT_TRUE(seen.insert(j[i].root).second);
      if (i) {
        EXPECT_TRUE(depthFirstLess(j[i - 1].root, j[i].root));
      }
    }
  }
  EXPECT_EQ(seen.size(), 5u);
  // As many jobs as subtrees: one each, even with equal sizes.
  std::vector<Subtree> eq(4);
  for (unsigned i = 0; i < 4; ++i) eq[i].root = TileKey{2, i, 0};
  for (const auto& j : assignJobs(eq, 4)) EXPECT_EQ(j.size(), 1u);
}

TEST(Jobs, ConfigHashCoversWhatThePartsDependOn) {
  const RunConfig a = parseConfig("input: /in\noutput: /out\n", "a", "");
  EXPECT_EQ(jobConfigHash(a), jobConfigHash(parseConfig("input: /in\noutput: /elsewhere\nbudget: {memory: 1GiB, threads: 3}\n"
                                                        "export: {draco: false}\nmerge: {enabled: false}\n",
                                                        "b", "")));
  EXPECT_NE(jobConfigHash(a), jobConfigHash(parseConfig("input: /in2\noutput: /out\n", "c", "")));
  EXPECT_NE(jobConfigHash(a), jobConfigHash(parseConfig("input: /in\noutput: /out\nlod: {target_ratio: 0.3}\n", "d", "")));
  EXPECT_NE(jobConfigHash(a), jobConfigHash(parseConfig("input: /in\noutput: /out\npipeline: [ingest, export]\n", "e", "")));
}

TEST(Jobs, ManifestRoundTripsAndBadOnesAreRefused) {
  const fs::path dir = fs::path(CITYLOD_TEST_TMP) / "jobs-unit";
  fs::create_directories(dir);
  Manifest m;
  m.dir = dir.string();
  m.config = "/c.yaml";
  m.configHash = "0123456789abcdef";
  m.input = "/in";
  m.output = "/out";
  m.cutLevel = 2;
  m.leafLevel = 3;
  m.tiles = 3;
  m.inputBytes = 165;
  m.allTiles = {"a", "b", "c"};
  const Cut c = cutAt(strip6(), 2);
  for (int j = 0; j < 2; ++j) {
    JobPart p;
    p.id = j;
    p.subtrees = {c.subtrees[std::size_t(j)]};
    p.tiles = 2;
    p.inputBytes = c.subtrees[std::size_t(j)].inputBytes;
    p.output = "/parts/" + std::to_string(j);
    p.store = p.output + "/.store";
    m.jobs.push_back(p);
  }
  std::ofstream(dir / "manifest.json") << manifestJson(m);
  const Manifest r = readManifest((dir / "manifest.json").string());
  EXPECT_EQ(manifestJson(r), manifestJson(m));
  EXPECT_EQ(r.jobs[1].roots(), (std::vector<TileKey>{{2, 0, 1}}));

  std::ofstream(dir / "bad.json") << "{\"format\": \"something\"}";
  EXPECT_THROW(readManifest((dir / "bad.json").string()), JobsError);
  std::ofstream(dir / "bad2.json") << "not json";
  EXPECT_THROW(readManifest((dir / "bad2.json").string()), JobsError);

  // The parts of this manifest do not exist: every one is named.
  const auto problems = checkParts(r);
  ASSERT_EQ(problems.size(), 2u);
  EXPECT_NE(problems[0].find("job 0: missing"), std::string::npos) << problems[0];
  EXPECT_NE(problems[1].find("job 1: missing"), std::string::npos) << problems[1];
}

TEST(Jobs, SlurmScriptRunsEachArrayTaskOnItsPart) {
  Manifest m;
  m.dir = "/plan";
  m.config = "/c.yaml";
  m.input = "/in";
  m.output = "/out";
  m.jobs.resize(4);
  RunConfig cfg = parseConfig("input: /in\noutput: /out\nbudget: {memory: 2GiB, threads: 8}\n", "c", "");
  SlurmOptions o;
  o.citylod = "/opt/citylod";
  o.time = "01:00:00";
  const std::string s = slurmArrayScript(m, o, cfg);
  EXPECT_EQ(s.rfind("#!/bin/bash\n", 0), 0u);
  EXPECT_NE(s.find("#SBATCH --array=0-3\n"), std::string::npos) << s;
  EXPECT_NE(s.find("#SBATCH --requeue\n"), std::string::npos);
  EXPECT_NE(s.find("#SBATCH --cpus-per-task=8\n"), std::string::npos);
  EXPECT_NE(s.find("#SBATCH --mem=3072M\n"), std::string::npos);
  EXPECT_NE(s.find("#SBATCH --time=01:00:00\n"), std::string::npos);
  EXPECT_NE(s.find("'/opt/citylod' build-job --config '/c.yaml' --manifest '/plan/manifest.json' --job \"${SLURM_ARRAY_TASK_ID}\""),
            std::string::npos)
      << s;
  // sbatch reads #SBATCH lines only before the first command.
  EXPECT_LT(s.rfind("#SBATCH"), s.find("\nset -euo"));
  o.maxParallel = 2;
  EXPECT_NE(slurmArrayScript(m, o, cfg).find("#SBATCH --array=0-3%2\n"), std::string::npos);
  const std::string mg = slurmMergeScript(m, o, cfg);
  EXPECT_NE(mg.find("'/opt/citylod' merge-jobs '/plan/manifest.json'"), std::string::npos) << mg;
  EXPECT_EQ(mg.find("--array"), std::string::npos);
}

// The colour plan file (engine/colour_phase.h ColourGlobal): canonical round trip; every
// truncation and every flipped bit either is refused or decodes to a plan that encodes back to
// the same bytes (no crash, no read past the end: the sanitizer suite runs this).
TEST(Jobs, ColourPlanFileRoundTripsAndCorruptionIsRefusedOrCanonical) {
  citylod::ColourGlobal g;
  for (std::uint32_t i = 0; i < 3; ++i) {
    citylod::ColourGlobal::Tile t;
    t.key = TileKey{4, 3 + i, 7};
    t.present = i != 1;
    t.bounds.min = {double(i), 2.0, -1.5};
    t.bounds.max = {double(i) + 100.0, 102.0, 30.25};
    t.originalHash = 0x1234567890abcdefull + i;
    t.geometryHash = 0xfeedface00000000ull + 7 * i;
    g.tiles.push_back(t);
  }
  g.borders.push_back({0, 1, std::string("CBS1\x01\x02\x03", 7)});
  g.borders.push_back({0, 2, std::string()});
  g.graph = std::string("CGS2graph-bytes\0x", 17);
  const std::string bytes = citylod::encodeColourGlobal(g);
  auto back = citylod::decodeColourGlobal(bytes);
  ASSERT_TRUE(back);
  ASSERT_EQ(back->tiles.size(), 3u);
  EXPECT_EQ(back->tiles[2].key, g.tiles[2].key);
  EXPECT_FALSE(back->tiles[1].present);
  EXPECT_EQ(back->tiles[0].bounds.max[2], 30.25);
  EXPECT_EQ(back->tiles[1].originalHash, g.tiles[1].originalHash);
  EXPECT_EQ(back->tiles[2].geometryHash, g.tiles[2].geometryHash);
  ASSERT_EQ(back->borders.size(), 2u);
  EXPECT_EQ(back->borders[0].record, g.borders[0].record);
  EXPECT_EQ(back->borders[1].b, 2u);
  EXPECT_EQ(back->graph, g.graph);
  EXPECT_EQ(citylod::encodeColourGlobal(*back), bytes);

  for (std::size_t n = 0; n < bytes.size(); ++n) EXPECT_FALSE(citylod::decodeColourGlobal(bytes.substr(0, n))) << n;
  EXPECT_FALSE(citylod::decodeColourGlobal(bytes + "x"));
  std::size_t refused = 0;
  for (std::size_t i = 0; i < bytes.size(); ++i)
    for (int bit = 0; bit < 8; ++bit) {
      std::string bad = bytes;
      bad[i] = char(bad[i] ^ (1 << bit));
      if (auto d = citylod::decodeColourGlobal(bad)) EXPECT_EQ(citylod::encodeColourGlobal(*d), bad) << i << ":" << bit;
      else ++refused;
    }
  EXPECT_GT(refused, bytes.size());  // lengths, counts, indices, key order and the magic are checked
}

// The stitch plan file (engine/stitch_phase.h StitchGlobal): round trip; truncations and flipped
// bits refused or decoded canonically.
TEST(Jobs, StitchPlanFileRoundTripsAndCorruptionIsRefusedOrCanonical) {
  citylod::StitchGlobal g;
  g.leaves = {TileKey{3, 1, 2}, TileKey{3, 2, 2}};
  std::sort(g.leaves.begin(), g.leaves.end(), citylod::depthFirstLess);
  g.records = {{"stitch/side/ab", std::string("\x01\x02\0\x03", 4)}, {"stitch/pair/abcd", "pair"}};
  const std::string bytes = citylod::encodeStitchGlobal(g);
  const auto back = citylod::decodeStitchGlobal(bytes);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->leaves, g.leaves);
  EXPECT_EQ(back->records, g.records);
  for (std::size_t n = 0; n < bytes.size(); ++n) EXPECT_FALSE(citylod::decodeStitchGlobal(bytes.substr(0, n))) << n;
  for (std::size_t i = 0; i < bytes.size(); ++i)
    for (int bit = 0; bit < 8; ++bit) {
      std::string bad = bytes;
      bad[i] = char(bad[i] ^ (1 << bit));
      if (auto d = citylod::decodeStitchGlobal(bad)) {
        EXPECT_EQ(citylod::encodeStitchGlobal(*d), bad) << i << ":" << bit;
      }
    }
}
