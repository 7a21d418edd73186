// Every config key changed on a finished build (issue 22 item 2): the rerun redoes exactly the
// phases that the key's description (engine/core/options.h OptionInfo::phase) names — no work
// in the phases before it, work from it on — and its output equals, file for file and byte for
// byte, a fresh build with the changed config. The keys come from configKeys(), so a new key is
// covered the day it is described. A small synthetic city (3 x 2 tiles, 128-pixel textures) with
// every phase on: stitch, colour, lod, merge, export.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "engine/config.h"
#include "tests/common/output_hash.h"
#include "tests/common/run_command.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

const fs::path kTmp = fs::path(CITYLOD_TEST_TMP) / ("options-" + std::to_string(::getpid()));
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";

struct Exit {
  int code = -1;
  std::string log;
};

Exit citylod(const std::vector<std::string>& args, const std::string& name) {
  const fs::path log = kTmp / (name + ".log");
  const pid_t pid = citylod::test_support::startProcess(kBin, args, log);
  int status = 0;
  Exit r;
  if (pid > 0 && waitpid(pid, &status, 0) == pid && WIFEXITED(status)) r.code = WEXITSTATUS(status);
  std::ifstream in(log);
  std::stringstream s;
  s << in.rdbuf();
  r.log = s.str();
  return r;
}

using Yaml = std::map<std::string, std::map<std::string, std::string>>;  // section ("" = top) -> key -> value

std::string yamlOf(const Yaml& y) {
  std::string t;
  for (const auto& [section, keys] : y) {
    if (!section.empty()) t += section + ":\n";
    for (const auto& [k, v] : keys) t += (section.empty() ? "" : "  ") + k + ": " + v + "\n";
  }
  return t;
}

/// The base: every phase on; the input and output paths are set per build.
Yaml base() {
  return {{"", {{"pipeline", "[ingest, colour, lod, export]"}}},
          {"budget", {{"memory", "512MiB"}, {"threads", "2"}}},
          {"stitch", {{"enabled", "true"}}}};
}

Exit build(Yaml y, const fs::path& out, const std::string& name) {
  y[""]["input"] = "'" + (kTmp / "city").string() + "'";
  y[""]["output"] = "'" + out.string() + "'";
  const fs::path cfg = kTmp / (name + ".yaml");
  std::ofstream(cfg) << yamlOf(y);
  return citylod({"build", "-c", cfg.string()}, name);
}

/// Work items each report stage did (items, not skipped ones).
std::map<std::string, long> work(const fs::path& out) {
  std::ifstream in(out / "report.json");
  const json r = json::parse(in);
  std::map<std::string, long> w;
  for (const auto& s : r["stages"]) w[s["name"].get<std::string>()] = s["items"].get<long>();
  return w;
}

// Keys a rerun cannot change in place, with why; the test fails if one of them is not a key.
const std::map<std::string, std::string> kNotRerun = {
    {"input", "another input: refused or rebuilt from scratch (tests/rerun RerunTest.AnotherProduction...)"},
    {"output", "another output folder is another build"},
    {"store", "another store is a fresh build"},
    {"report", "moves the report, which the test reads"},
    {"ingest.format", "only one format reads a given input"},
    {"budget.memory", "the base's own budget; budget.threads stands for the run keys"},
};

TEST(OptionsRerun, EveryKeyRedoesExactlyItsPhasesAndEqualsAFreshBuild) {
  fs::remove_all(kTmp);
  fs::create_directories(kTmp);
  ASSERT_EQ(citylod({"synth", (kTmp / "city").string(), "--tiles-x", "3", "--tiles-y", "2", "--seed", "5",
                     "--texture-size", "128"},
                    "synth")
                .code,
            0);
  const fs::path first = kTmp / "first";
  Exit r = build(base(), first, "first");
  ASSERT_EQ(r.code, 0) << r.log;

  // The report's stages in phase order (the merge pass runs inside export's stage).
  const std::vector<std::pair<citylod::Phase, std::string>> order = {
      {citylod::Phase::Ingest, "ingest"}, {citylod::Phase::Stitch, "stitch"}, {citylod::Phase::Colour, "colour"},
      {citylod::Phase::Lod, "lod"},       {citylod::Phase::Export, "export"}};
  std::set<std::string> keys;
  int checked = 0;
  for (const citylod::ConfigKey& k : citylod::configKeys()) {
    keys.insert(k.key);
    if (kNotRerun.count(k.key)) continue;
    SCOPED_TRACE(k.key);
    const auto dot = k.key.find('.');
    const std::string section = dot == std::string::npos ? "" : k.key.substr(0, dot);
    const std::string key = dot == std::string::npos ? k.key : k.key.substr(dot + 1);
    std::string value = k.info.example;
    if (k.key == "pipeline") value = "[ingest, lod, export]";  // the example is the base's value
    if (k.key == "stitch.enabled") value = "false";
    if (k.key == "trace") value = "'" + (kTmp / "trace.json").string() + "'";
    Yaml changed = base();
    changed[section][key] = value;

    const fs::path rerun = kTmp / "rerun", fresh = kTmp / "fresh";
    fs::remove_all(rerun);
    fs::remove_all(fresh);
    fs::copy(first, rerun, fs::copy_options::recursive);
    const std::string tag = k.key;
    r = build(changed, rerun, "rerun-" + tag);
    ASSERT_EQ(r.code, 0) << r.log;
    const auto w = work(rerun);
    for (const auto& [phase, stage] : order) {
      const long items = w.count(stage) ? w.at(stage) : 0;
      if (k.info.phase == citylod::Phase::Run || phase < k.info.phase) {
        EXPECT_EQ(items, 0) << "phase " << citylod::phaseName(phase) << " redid " << items << " item(s) for " << k.key
                            << ": " << value << "\n" << r.log;
      }
    }
    if (k.info.phase != citylod::Phase::Run) {
      long later = 0;
      for (const auto& [phase, stage] : order)
        if (phase >= k.info.phase && w.count(stage)) later += w.at(stage);
      EXPECT_GT(later, 0) << "nothing redone from phase " << citylod::phaseName(k.info.phase) << " on\n" << r.log;
    }
    r = build(changed, fresh, "fresh-" + tag);
    ASSERT_EQ(r.code, 0) << r.log;
    const std::string diff =
        citylod::test_support::diffOutputs(citylod::test_support::hashOutput(fresh), citylod::test_support::hashOutput(rerun));
    EXPECT_TRUE(diff.empty()) << "the rerun with " << k.key << ": " << value << " differs from a fresh build:\n" << diff;
    ++checked;
  }
  for (const auto& [key, why] : kNotRerun) EXPECT_TRUE(keys.count(key)) << key << " is no longer a key";
  EXPECT_GT(checked, 45);
  if (!HasFailure()) fs::remove_all(kTmp);
}

}  // namespace
