// Subtree jobs end to end (issue 9): production5 planned as 3 jobs, the parts built one after
// another, merged, and compared with a single-machine build of the same config: the same
// content files and tileset.json, byte for byte. Also: merge refuses while a part is missing or
// was built with another config, and names which; a part refuses a config that is not the
// planned one; a colour plan changed since plan is refused. With colour balancing: the plan
// solves the tile graph once, the parts balance their leaves with it, the merge changes nothing.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "tests/common/run_command.h"
#include "tools/check/check.h"

namespace fs = std::filesystem;
using nlohmann::json;
using citylod::test_support::CmdResult;
using citylod::test_support::q;
using citylod::test_support::run;

namespace {

const fs::path kData = CITYLOD_DATA_DIR;
const fs::path kTmp = fs::path(CITYLOD_TEST_TMP) / "jobs";
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";

std::string readFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// tileset.json and every content file of an output folder: relative path -> bytes.
std::map<std::string, std::string> outputFiles(const fs::path& dir) {
  std::map<std::string, std::string> files;
  files["tileset.json"] = readFile(dir / "tileset.json");
  for (const auto& e : fs::recursive_directory_iterator(dir / "tiles"))
    if (e.is_regular_file()) files[fs::relative(e.path(), dir).generic_string()] = readFile(e.path());
  return files;
}

// With stitching and colour balancing by default: the plan stitches every border, samples it
// and solves the tile graph once, the parts stitch and balance their own leaves with that.
void writeConfig(const fs::path& path, const fs::path& output, const std::string& extra = "",
                 const std::string& pipeline = "[ingest, colour, lod, export]", bool stitch = true) {
  std::ofstream(path) << "input: " << (kData / "cc-osgb-production5").string() << "\noutput: " << output.string()
                      << "\npipeline: " << pipeline << "\nstitch:\n  enabled: " << (stitch ? "true" : "false")
                      << "\nlod:\n  texture: downscale\n" << extra;
}

CmdResult timed(const std::string& what, const std::string& cmd) {
  const auto t0 = std::chrono::steady_clock::now();
  CmdResult r = run(cmd);
  std::printf("%s: %.1f s\n", what.c_str(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return r;
}

}  // namespace

TEST(JobsE2E, Production5AsThreeJobsEqualsTheSingleMachineBuild) {
  if (!fs::exists(kData / "cc-osgb-production5" / "metadata.xml")) GTEST_SKIP() << "no production5 in " << kData;
  fs::remove_all(kTmp);
  fs::create_directories(kTmp);
  const fs::path single = kTmp / "single", merged = kTmp / "merged", plan = kTmp / "plan";
  writeConfig(kTmp / "single.yaml", single);
  writeConfig(kTmp / "jobs.yaml", merged);
  writeConfig(kTmp / "other.yaml", kTmp / "other", "  target_ratio: 0.3\n", "[ingest, lod, export]", false);

  CmdResult r = timed("single-machine build", q(kBin) + " build -c " + q(kTmp / "single.yaml"));
  ASSERT_EQ(r.code, 0) << r.out;

  r = timed("plan (with the colour pass)", q(kBin) + " plan " + q(kTmp / "jobs.yaml") + " --jobs 3 --out " + q(plan));
  ASSERT_EQ(r.code, 0) << r.out;
  const json m = json::parse(readFile(plan / "manifest.json"));
  EXPECT_EQ(m["cut_level"], 2);
  ASSERT_EQ(m["jobs"].size(), 3u);
  ASSERT_TRUE(m["colour_plan"].is_object()) << m.dump(2);
  ASSERT_TRUE(m["stitch_plan"].is_object()) << m.dump(2);
  EXPECT_TRUE(fs::is_regular_file(plan / m["stitch_plan"]["file"].get<std::string>()));
  EXPECT_TRUE(fs::is_regular_file(plan / m["colour_plan"]["file"].get<std::string>()));
  EXPECT_FALSE(fs::exists(plan / "colour-plan/.store")) << "the plan's own ingest is dropped";
  std::set<std::string> tiles;
  for (const auto& j : m["jobs"]) {
    EXPECT_EQ(j["tiles"], 2) << j.dump();  // one level-2 subtree of two 100 m tiles each
    for (const auto& s : j["subtrees"])
      for (const auto& t : s["tiles"]) EXPECT_TRUE(tiles.insert(t.get<std::string>()).second);
  }
  EXPECT_EQ(tiles.size(), 6u);
  const std::string sbatch = readFile(plan / "citylod.sbatch");
  EXPECT_NE(sbatch.find("#SBATCH --array=0-2"), std::string::npos) << sbatch;
  EXPECT_NE(sbatch.find("#SBATCH --requeue"), std::string::npos) << sbatch;

  const std::string manifest = q(plan / "manifest.json");
  r = run(q(kBin) + " merge-jobs " + manifest);
  EXPECT_EQ(r.code, 2) << r.out;
  for (const char* job : {"job 0: missing", "job 1: missing", "job 2: missing"})
    EXPECT_NE(r.out.find(job), std::string::npos) << job << "\n" << r.out;

  for (int k : {0, 1}) {
    // Both spellings: `build-job --manifest M --job K` and `build --manifest M --job K`.
    r = timed("part " + std::to_string(k),
              q(kBin) + (k == 0 ? " build-job" : " build") + " --manifest " + manifest + " --job " + std::to_string(k));
    ASSERT_EQ(r.code, 0) << r.out;
  }
  EXPECT_FALSE(fs::exists(plan / "parts/job-0/tileset.json")) << "a part writes no tileset";
  {
    const json rep = json::parse(readFile(plan / "parts/job-0/report.json"));
    for (const auto& l : rep["levels"]) EXPECT_GE(l["level"].get<int>(), 2) << "a part builds nothing above the cut";
  }
  // A part with a config that is not the planned one is refused.
  r = run(q(kBin) + " build-job --config " + q(kTmp / "other.yaml") + " --manifest " + manifest + " --job 2");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("differs from the manifest"), std::string::npos) << r.out;
  r = run(q(kBin) + " merge-jobs " + manifest);
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("1 of 3 parts"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("job 2: missing"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("job 0:"), std::string::npos) << r.out;

  {  // A colour plan changed since plan is refused, naming it.
    const fs::path cp = plan / "colour.plan";
    const std::string good = readFile(cp);
    std::string bad = good;
    bad[bad.size() / 2] = char(bad[bad.size() / 2] ^ 0x40);
    std::ofstream(cp, std::ios::binary | std::ios::trunc) << bad;
    r = run(q(kBin) + " build-job --manifest " + manifest + " --job 2");
    EXPECT_EQ(r.code, 2) << r.out;
    EXPECT_NE(r.out.find("colour.plan: the colour plan's hash differs"), std::string::npos) << r.out;
    std::ofstream(cp, std::ios::binary | std::ios::trunc) << good;
  }
  r = timed("part 2", q(kBin) + " build-job --manifest " + manifest + " --job 2");
  ASSERT_EQ(r.code, 0) << r.out;
  {
    const json rep = json::parse(readFile(plan / "parts/job-2/report.json"));
    EXPECT_EQ(rep["colour"]["tiles"], 2) << rep["colour"].dump();
    EXPECT_EQ(rep["colour"]["tilesInPlan"], 6) << rep["colour"].dump();
    EXPECT_EQ(rep["colour"]["bordersSampled"], 0) << "a part samples no border: " << rep["colour"].dump();
    EXPECT_EQ(rep["colour"]["tilesChanged"], 2) << rep["colour"].dump();
    EXPECT_EQ(rep["stitch"]["tilesChanged"], 2) << rep["stitch"].dump();
  }

  // Parts built with another config: a plan of other.yaml pointed at these parts refuses them all.
  r = run(q(kBin) + " plan " + q(kTmp / "other.yaml") + " --jobs 3 --out " + q(kTmp / "plan-other"));
  ASSERT_EQ(r.code, 0) << r.out;
  {
    json o = json::parse(readFile(kTmp / "plan-other/manifest.json"));
    for (std::size_t i = 0; i < o["jobs"].size(); ++i) o["jobs"][i]["store"] = m["jobs"][i]["store"];
    std::ofstream(kTmp / "plan-other/manifest.json") << o.dump(2);
  }
  r = run(q(kBin) + " merge-jobs " + q(kTmp / "plan-other/manifest.json"));
  EXPECT_EQ(r.code, 2) << r.out;
  for (const char* job : {"job 0: built with config hash", "job 1: built with config hash", "job 2: built with config hash"})
    EXPECT_NE(r.out.find(job), std::string::npos) << job << "\n" << r.out;
  EXPECT_FALSE(fs::exists(kTmp / "other/tileset.json"));

  r = timed("merge", q(kBin) + " merge-jobs " + manifest);
  ASSERT_EQ(r.code, 0) << r.out;
  {  // the merge finds every leaf balanced by its part: nothing sampled, solved or applied again
    const json rep = json::parse(readFile(merged / "report.json"));
    EXPECT_EQ(rep["colour"]["tilesSkipped"], 6) << rep["colour"].dump();
    EXPECT_EQ(rep["colour"]["bordersSampled"], 0) << rep["colour"].dump();
    EXPECT_EQ(rep["colour"]["graphReused"], true) << rep["colour"].dump();
  }
  const auto chk = citylod::checkTileset((merged / "tileset.json").string(), {});
  EXPECT_FALSE(chk.diagnostics.hasErrors()) << chk.diagnostics.summary();
  EXPECT_GE(chk.depth, 3);
  {  // gltf-validator on every content and its Draco-decoded twin, as the Cli tests do
    citylod::TilesetCheckOptions o;
    o.writeDecodedTo = (kTmp / "decoded").string();
    const auto dec = citylod::checkTileset((merged / "tileset.json").string(), o);
    EXPECT_FALSE(dec.diagnostics.hasErrors()) << dec.diagnostics.summary();
    const fs::path src = CITYLOD_SOURCE_DIR;
    if (!fs::exists(src / "node_modules" / "gltf-validator")) {
      ADD_FAILURE() << "gltf-validator is not installed: run ./run deps (npm ci)";
    } else {
      const CmdResult v = run("node " + q(src / "tools/check/validate_gltf.mjs") + " " + q(merged) + " " + q(kTmp / "decoded") + " --quiet");
      EXPECT_EQ(v.code, 0) << v.out;
    }
  }

  {  // stitched on both sides of every job border: no crack at any level
    const CmdResult c = run(q(kBin) + " cracks " + q(merged / "tileset.json"));
    EXPECT_EQ(c.code, 0) << c.out;
    EXPECT_NE(c.out.find("cracks: ok"), std::string::npos) << c.out;
  }
  const auto a = outputFiles(single), b = outputFiles(merged);
  ASSERT_GT(a.size(), 6u);
  for (const auto& [path, bytes] : a) {
    auto it = b.find(path);
    if (it == b.end()) {
      ADD_FAILURE() << path << " is missing from the merged build";
      continue;
    }
    EXPECT_TRUE(it->second == bytes) << path << " differs (" << bytes.size() << " vs " << it->second.size() << " bytes)";
  }
  for (const auto& [path, bytes] : b) EXPECT_TRUE(a.count(path)) << path << " is only in the merged build";

  // Merging again (`merge`, the alias of merge-jobs) resumes: nothing copied, the same files.
  r = run(q(kBin) + " merge " + manifest);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("0 nodes copied"), std::string::npos) << r.out;
  EXPECT_TRUE(outputFiles(merged) == b);
}
