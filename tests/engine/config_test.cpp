#include <gtest/gtest.h>

#include "engine/config.h"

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
