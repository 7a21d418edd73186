#include <gtest/gtest.h>

#include "engine/config.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

using namespace citylod;

namespace {
std::string errorOf(const std::string& yaml) {
  try {
    parseConfig(yaml, "test.yaml", "/base");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(Config, DefaultsAndRelativePaths) {
  const RunConfig c = parseConfig("input: in\noutput: out\n", "test.yaml", "/base");
  EXPECT_EQ(c.input, "/base/in");
  EXPECT_EQ(c.output, "/base/out");
  EXPECT_EQ(c.store, "/base/out/.store");
  EXPECT_EQ(c.budget.memoryBytes, std::size_t(2) << 30);
  EXPECT_EQ(c.pipeline.size(), 3u);
  EXPECT_EQ(c.lod.texture, "rebuild");
}

TEST(Config, SrsFileIsRelativeToTheConfigFolder) {
  const std::string dir = std::string(CITYLOD_TEST_TMP) + "/config-srs";
  std::filesystem::create_directories(dir + "/sub");
  std::ofstream(dir + "/sub/crs.wkt") << "PROJCS[\"x\"]";
  const RunConfig f = parseConfig("input: in\noutput: out\ngeoref: {srs: sub/crs.wkt}\n", "t.yaml", dir);
  EXPECT_EQ(f.ingest.georef.srs, dir + "/sub/crs.wkt");
  const RunConfig e = parseConfig("input: in\noutput: out\ngeoref: {srs: 'EPSG:4547'}\n", "t.yaml", dir);
  EXPECT_EQ(e.ingest.georef.srs, "EPSG:4547");  // no file: as written
  const RunConfig a = parseConfig("input: in\noutput: out\ngeoref: {srs: /no/such.wkt}\n", "t.yaml", dir);
  EXPECT_EQ(a.ingest.georef.srs, "/no/such.wkt");
}

TEST(Config, UnknownKeyNamesItsPlace) {
  const std::string e = errorOf("input: a\noutput: b\nlod:\n  target_ratoi: 0.3\n");
  EXPECT_NE(e.find("test.yaml:4:3"), std::string::npos) << e;
  EXPECT_NE(e.find("lod.target_ratoi: unknown key"), std::string::npos) << e;
  EXPECT_NE(e.find("target_ratio"), std::string::npos) << "lists the known keys: " << e;
}

TEST(Config, UnknownTopLevelKey) {
  const std::string e = errorOf("input: a\noutput: b\nbudjet: {memory: 1GiB}\n");
  EXPECT_NE(e.find("budjet: unknown key"), std::string::npos) << e;
}

TEST(Config, BadValuesAreErrors) {
  EXPECT_NE(errorOf("input: a\noutput: b\nlod: {target_ratio: 2}\n").find("lod.target_ratio"), std::string::npos);
  EXPECT_NE(errorOf("input: a\noutput: b\nbudget: {memory: lots}\n").find("budget.memory"), std::string::npos);
  EXPECT_NE(errorOf("input: a\noutput: b\nexport: {draco: maybe}\n").find("export.draco: expected true or false"),
            std::string::npos);
  EXPECT_NE(errorOf("input: a\noutput: b\npipeline: [ingest, frobnicate]\n").find("must be one of"), std::string::npos);
  EXPECT_NE(errorOf("output: b\n").find("input: required"), std::string::npos);
  EXPECT_NE(errorOf("input: [a\n").find("YAML syntax error"), std::string::npos);
}

TEST(Config, ByteSizes) {
  EXPECT_EQ(parseByteSize("2GiB"), std::size_t(2) << 30);
  EXPECT_EQ(parseByteSize("512 MiB"), std::size_t(512) << 20);
  EXPECT_EQ(parseByteSize("1000000"), 1000000u);
  EXPECT_EQ(parseByteSize("1.5GB"), 1500000000u);
  EXPECT_THROW(parseByteSize("-1G"), ConfigError);
  EXPECT_THROW(parseByteSize("12 parsecs"), ConfigError);
}

TEST(Config, ResolvedConfigParsesBackToTheSame) {
  RunConfig c = parseConfig("input: /in\noutput: /out\nlod: {target_ratio: 0.3}\nbudget: {memory: 64MiB}\n", "t", "");
  const RunConfig d = parseConfig(resolvedConfigYaml(c), "resolved", "");
  EXPECT_EQ(resolvedConfigYaml(c), resolvedConfigYaml(d));
  EXPECT_DOUBLE_EQ(d.lod.targetRatio, 0.3);
  EXPECT_EQ(d.budget.memoryBytes, std::size_t(64) << 20);
  EXPECT_EQ(stageConfigHash(c, "lod"), stageConfigHash(d, "lod"));
  c.lod.targetRatio = 0.5;
  EXPECT_NE(stageConfigHash(c, "lod"), stageConfigHash(d, "lod"));
  EXPECT_EQ(stageConfigHash(c, "ingest"), stageConfigHash(d, "ingest")) << "lod options do not invalidate ingest";
}

TEST(Config, DuplicateKeysAreErrors) {
  const std::string e = errorOf("input: a\noutput: b\nlod:\n  jpeg_quality: 70\n  jpeg_quality: 90\n");
  EXPECT_NE(e.find("test.yaml:5:3: lod.jpeg_quality: key given twice (first on line 4)"), std::string::npos) << e;
  const std::string top = errorOf("input: a\noutput: b\ninput: c\n");
  EXPECT_NE(top.find("test.yaml:3:1: input: key given twice"), std::string::npos) << top;
}

TEST(Config, ByteSizesReadBackInBinaryUnits) {
  const RunConfig c = parseConfig("input: /in\noutput: /out\nbudget: {memory: 1536MiB}\nmerge: {min_bytes: 0}\n", "t", "");
  const std::string y = resolvedConfigYaml(c);
  EXPECT_NE(y.find("memory: 1536MiB"), std::string::npos) << y;
  EXPECT_NE(y.find("min_bytes: 0"), std::string::npos) << y;
  EXPECT_NE(y.find("target_ratio: [0.8, 0.8, 0.25]"), std::string::npos) << "shortest round-trip numbers: " << y;
}

// Every key, described once (engine/core/options.h): its example parses, differs from the
// default, survives the resolved YAML, and changes exactly the hashes of the phase it names and
// of the phases after it; a key of no phase changes no hash. Every phase is on in the base.
using Yaml = std::map<std::string, std::map<std::string, std::string>>;  // section ("" = top) -> key -> value

std::string yamlOf(const Yaml& y) {
  std::string t;
  for (const auto& [section, keys] : y) {
    if (!section.empty()) t += section + ":\n";
    for (const auto& [k, v] : keys) t += (section.empty() ? "" : "  ") + k + ": " + v + "\n";
  }
  return t;
}

const Yaml kAllPhasesOn = {{"", {{"input", "/in"}, {"output", "/out"}, {"pipeline", "[ingest, colour, lod, export]"}}},
                           {"stitch", {{"enabled", "true"}}}};

/// The value a test sets for a key: its example, or where the example is the all-on base's own
/// value, the other one.
std::string changedValue(const ConfigKey& k) {
  if (k.key == "pipeline") return "[ingest, lod, export]";
  if (k.key == "stitch.enabled") return "false";
  return k.info.example;
}

TEST(Config, EveryKeyEntersExactlyItsPhases) {
  const RunConfig a = parseConfig(yamlOf(kAllPhasesOn), "t", "");
  const std::vector<std::string> stages = {"ingest", "stitch", "colour", "lod", "merge", "export"};
  const std::vector<ConfigKey> keys = configKeys();
  ASSERT_GT(keys.size(), 50u);
  std::set<std::string> seen;
  for (const ConfigKey& k : keys) {
    SCOPED_TRACE(k.key);
    EXPECT_TRUE(seen.insert(k.key).second) << "a key described twice";
    EXPECT_FALSE(k.info.doc.empty());
    if (k.info.example.empty()) {  // only ingest.format: one format reads a given input
      EXPECT_EQ(k.key, "ingest.format");
      continue;
    }
    const auto dot = k.key.find('.');
    const std::string section = dot == std::string::npos ? "" : k.key.substr(0, dot);
    Yaml y = kAllPhasesOn;
    y[section][dot == std::string::npos ? k.key : k.key.substr(dot + 1)] = changedValue(k);
    RunConfig b;
    ASSERT_NO_THROW(b = parseConfig(yamlOf(y), "t", "")) << yamlOf(y);
    EXPECT_NE(resolvedConfigYaml(a), resolvedConfigYaml(b)) << "the example must differ from the default";
    EXPECT_EQ(resolvedConfigYaml(b), resolvedConfigYaml(parseConfig(resolvedConfigYaml(b), "r", "")));
    const auto first = std::find(stages.begin(), stages.end(), phaseName(k.info.phase));
    for (auto s = stages.begin(); s != stages.end(); ++s) {
      if (k.info.phase == Phase::Run || s < first)
        EXPECT_EQ(stageConfigHash(a, *s), stageConfigHash(b, *s)) << "phase " << *s << " must not depend on it";
      else
        EXPECT_NE(stageConfigHash(a, *s), stageConfigHash(b, *s)) << "phase " << *s << " must depend on it";
    }
  }
}

TEST(Config, ReadmeTableIsTheOptionsTable) {
  std::ifstream in(std::string(CITYLOD_SOURCE_DIR) + "/README.md");
  std::stringstream s;
  s << in.rdbuf();
  const std::string readme = s.str();
  const std::string begin = "<!-- citylod options --markdown: begin -->\n", end = "<!-- citylod options --markdown: end -->";
  const auto b = readme.find(begin), e = readme.find(end);
  ASSERT_NE(b, std::string::npos) << "README.md lacks the marker " << begin;
  ASSERT_NE(e, std::string::npos);
  EXPECT_EQ(readme.substr(b + begin.size(), e - b - begin.size()), configKeysMarkdown())
      << "README.md's config table is not `citylod options --markdown`: paste its output between the markers";
}

// lod.simplify_borders decimates each level's node sides apart from the others: with it the merge
// pass merges whole levels (stages/merge), so the two go together.
TEST(Config, SimplifyBordersGoesWithTheMergePass) {
  EXPECT_EQ(errorOf("input: in\noutput: out\nlod: {simplify_borders: true}\n"), "");
  EXPECT_EQ(errorOf("input: in\noutput: out\nlod: {simplify_borders: true}\nmerge: {enabled: false}\n"), "");
}
