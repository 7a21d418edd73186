// Kill-and-resume (issue 7, item 3): SIGKILL `citylod build` at random moments, restart it on
// the same output folder each time, and check that the final output equals an uninterrupted
// run byte for byte and that the store is consistent. Also: a config change on an existing
// output is detected, the log says what is redone, and the result equals a fresh build.
#include <gtest/gtest.h>

#include "tests/common/output_hash.h"
#include "tests/common/run_command.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "storage/tile_store.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

using citylod::test_support::diffOutputs;
using citylod::test_support::hashOutput;

// One folder per process: CTest runs this file's tests as separate processes, in parallel.
const fs::path kTmp = fs::path(CITYLOD_TEST_TMP) / ("resume-" + std::to_string(::getpid()));
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";
const fs::path kCity = kTmp / "city";
const fs::path kRef = kTmp / "A";

/// How a child run ended.
struct Exit {
  bool killed = false;  ///< ended by our SIGKILL
  int code = -1;        ///< exit status when it exited normally
  double seconds = 0;
};

/// Runs `citylod args...` (fork + execv), stdout and stderr to `logFile`. With `killAfter` > 0 the
/// child is sent SIGKILL after that many seconds unless it ended before.
Exit spawn(const std::vector<std::string>& args, const fs::path& logFile, double killAfter = 0) {
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = citylod::test_support::startProcess(kBin, args, logFile);
  Exit e;
  if (pid < 0) return e;
  int status = 0;
  if (killAfter > 0) {
    const auto deadline = t0 + std::chrono::duration<double>(killAfter);
    for (;;) {
      const pid_t r = waitpid(pid, &status, WNOHANG);
      if (r == pid) break;
      if (std::chrono::steady_clock::now() >= deadline) {
        kill(pid, SIGKILL);
        waitpid(pid, &status, 0);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  } else {
    waitpid(pid, &status, 0);
  }
  e.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  e.killed = WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL;
  e.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return e;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<std::string> buildArgs(const fs::path& out, const std::string& threads = "2") {
  return {"build", kCity.string(), out.string(), "--threads", threads, "--memory", "512MiB"};
}

/// The store of a finished build: every node has a mesh and a completion record for ingest
/// (leaf) or lod (internal); every tile of the output tree (the merge plan, meta "merge.plan")
/// with content has an export record, and no other node has one; no failure records. Returns
/// the node keys.
std::vector<std::string> checkStore(const fs::path& out, std::size_t* exports = nullptr) {
  std::vector<std::string> keys;
  citylod::TileStore::Options so;
  so.path = (out / ".store").string();
  so.readOnly = true;
  auto store = citylod::TileStore::open(so);
  auto txn = store->read();
  const auto sources = txn.listSources();
  EXPECT_EQ(sources.size(), 16u);
  const auto nodes = txn.listNodes();
  EXPECT_GT(nodes.size(), sources.size());
  const auto planText = txn.getMeta("merge.plan");
  EXPECT_TRUE(planText.has_value()) << "no merge plan in the store";
  std::map<std::string, bool> tileHasContent;
  const json plan = planText ? json::parse(*planText) : json::object();
  if (plan.contains("nodes"))
    for (const auto& t : plan["nodes"]) tileHasContent[t["key"].get<std::string>()] = !t["content"].empty();
  EXPECT_FALSE(tileHasContent.empty());
  std::size_t exported = 0;
  for (const auto& n : nodes) {
    keys.push_back(n.key.name());
    EXPECT_TRUE(txn.getMesh(n.key, false).has_value()) << n.key.name() << ": node without a mesh";
    const bool ingest = txn.getDone("ingest", n.key).has_value();
    const bool lod = txn.getDone("lod", n.key).has_value();
    EXPECT_TRUE(ingest != lod) << n.key.name() << ": done ingest " << ingest << ", done lod " << lod;
    const bool exp = txn.getDone("export", n.key).has_value();
    const auto it = tileHasContent.find(n.key.name());
    const bool want = it != tileHasContent.end() && it->second;
    EXPECT_EQ(exp, want) << n.key.name() << ": export record " << exp << ", output tile with content " << want;
    exported += exp;
  }
  if (exports) *exports = exported;
  for (const auto& s : sources) EXPECT_TRUE(txn.getNode(s.key).has_value()) << s.name << ": source without a node";
  const auto failures = txn.listFailures();
  for (const auto& [stage, key, msg] : failures) ADD_FAILURE() << "failure record " << stage << " " << key.name() << ": " << msg;
  std::sort(keys.begin(), keys.end());
  EXPECT_TRUE(std::adjacent_find(keys.begin(), keys.end()) == keys.end()) << "duplicated node";
  return keys;
}

std::vector<fs::path> tmpFiles(const fs::path& dir) {
  std::vector<fs::path> t;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().extension() == ".tmp") t.push_back(e.path());
  return t;
}

json readJson(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

double gRefSeconds = 0;

}  // namespace

class Resume : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    fs::remove_all(kTmp);
    fs::create_directories(kTmp);
    const Exit s = spawn({"synth", kCity.string(), "--tiles-x", "4", "--tiles-y", "4", "--seed", "9", "--texture-size", "256"},
                         kTmp / "synth.log");
    ASSERT_EQ(s.code, 0) << slurp(kTmp / "synth.log");
    // The reference: one uninterrupted build, timed to spread the kills over a run.
    const Exit a = spawn(buildArgs(kRef), kTmp / "A.log");
    ASSERT_EQ(a.code, 0) << slurp(kTmp / "A.log");
    gRefSeconds = a.seconds;
  }
  static void TearDownTestSuite() {
    if (!::testing::Test::HasFailure()) fs::remove_all(kTmp);
  }
};

TEST_F(Resume, KilledRunsResumeToTheUninterruptedOutput) {
  ASSERT_GT(gRefSeconds, 0) << "reference build failed";
  const auto ref = hashOutput(kRef);
  ASSERT_TRUE(ref.count("tileset.json"));
  ASSERT_GT(ref.size(), 4u);
  const auto refKeys = checkStore(kRef);

  const fs::path b = kTmp / "B";
  std::mt19937_64 rng(20261213);
  // Each restart resumes where the killed one stopped, so short delays (a few percent to half a
  // reference run) walk the kills across the whole build: planning, ingest, lod, export and the
  // tileset write. A run that finishes before its kill is fine (later ones then kill no-op runs).
  std::uniform_real_distribution<double> delay(0.03 * gRefSeconds, 0.45 * gRefSeconds);
  int killed = 0;
  for (int i = 0; i < 8; ++i) {
    const double d = delay(rng);
    const fs::path log = kTmp / ("B-kill" + std::to_string(i) + ".log");
    const Exit e = spawn(buildArgs(b), log, d);
    if (e.killed) ++killed;
    else ASSERT_EQ(e.code, 0) << "run " << i << " (not killed) failed:\n" << slurp(log);
    std::printf("run %d: kill after %.3f s (reference run %.3f s): %s after %.3f s\n", i, d, gRefSeconds,
                e.killed ? "killed" : "finished", e.seconds);
  }
  EXPECT_GE(killed, 3) << "too few runs were actually interrupted to test resuming";
  const Exit fin = spawn(buildArgs(b), kTmp / "B-final.log");
  ASSERT_EQ(fin.code, 0) << slurp(kTmp / "B-final.log");

  const auto got = hashOutput(b);
  EXPECT_EQ(got.size(), ref.size());
  const std::string diff = diffOutputs(ref, got);
  EXPECT_TRUE(diff.empty()) << "resumed output differs from the uninterrupted one:\n" << diff;
  EXPECT_EQ(slurp(b / "tileset.json"), slurp(kRef / "tileset.json"));

  const auto keys = checkStore(b);
  EXPECT_EQ(keys, refKeys) << "the resumed store has other nodes than the reference";
  const auto tmps = tmpFiles(b);
  EXPECT_TRUE(tmps.empty()) << tmps.size() << " .tmp file(s) left, e.g. " << tmps.front();
  const json rep = readJson(b / "report.json");
  EXPECT_TRUE(rep["failures"].empty()) << rep["failures"].dump();
}

namespace {

fs::path writeConfig(const fs::path& out, const std::string& extra) {
  const fs::path cfg = out.string() + ".yaml";
  std::ofstream(cfg) << "input: '" << kCity.string() << "'\noutput: '" << out.string()
                     << "'\nbudget: {memory: 512MiB, threads: 2}\n" << extra;
  return cfg;
}

/// The number in "stage 'NAME' redoes its N finished item(s)", or -1 if the log has no such line.
long redone(const std::string& log, const std::string& stage) {
  const std::string pat = "stage '" + stage + "' redoes its ";
  const auto p = log.find(pat);
  if (p == std::string::npos) return -1;
  return std::stol(log.substr(p + pat.size()));
}

long itemsRun(const json& report, const std::string& stage) {
  for (const auto& s : report["stages"])
    if (s["name"] == stage) return s["items"].get<long>();
  return -1;
}

}  // namespace

TEST_F(Resume, ConfigChangeIsDetectedAndRedoneToTheFreshResult) {
  ASSERT_GT(gRefSeconds, 0) << "reference build failed";
  const fs::path c = kTmp / "C", d = kTmp / "D";
  // C: a default build, then draco_speed changes (export only), then lod.target_ratio (lod and
  // export, not ingest), then export.b3dm (export only, new content paths).
  Exit e = spawn({"build", "-c", writeConfig(c, "").string()}, kTmp / "C0.log");
  ASSERT_EQ(e.code, 0) << slurp(kTmp / "C0.log");
  std::size_t exports0 = 0, exports = 0;
  const std::size_t nodes = checkStore(c, &exports0).size();
  const std::size_t leaves = 16, internal = nodes - leaves;
  ASSERT_GT(exports0, 0u);

  e = spawn({"build", "-c", writeConfig(c, "export: {draco_speed: 3}\n").string()}, kTmp / "C1.log");
  ASSERT_EQ(e.code, 0) << slurp(kTmp / "C1.log");
  std::string log = slurp(kTmp / "C1.log");
  EXPECT_EQ(redone(log, "export"), long(exports0)) << log;
  EXPECT_EQ(redone(log, "ingest"), -1) << log;
  EXPECT_EQ(redone(log, "lod"), -1) << log;
  json rep = readJson(c / "report.json");
  EXPECT_EQ(itemsRun(rep, "ingest"), 0);
  EXPECT_EQ(itemsRun(rep, "lod"), 0);
  EXPECT_EQ(itemsRun(rep, "export"), long(exports0));

  const std::string both = "export: {draco_speed: 3}\nlod: {target_ratio: 0.3}\n";
  e = spawn({"build", "-c", writeConfig(c, both).string()}, kTmp / "C2.log");
  ASSERT_EQ(e.code, 0) << slurp(kTmp / "C2.log");
  log = slurp(kTmp / "C2.log");
  EXPECT_EQ(redone(log, "ingest"), -1) << log;
  EXPECT_EQ(redone(log, "lod"), long(internal)) << log;
  EXPECT_EQ(redone(log, "export"), long(exports0)) << log;
  rep = readJson(c / "report.json");
  EXPECT_EQ(itemsRun(rep, "ingest"), 0);
  EXPECT_EQ(itemsRun(rep, "lod"), long(internal));
  checkStore(c, &exports);
  EXPECT_EQ(itemsRun(rep, "export"), long(exports));

  // The merge options change (sibling sets below 1 MiB merged: this small city collapses):
  // export only, and the output tree follows.
  const std::size_t exports2 = exports;
  const std::string bigMerge = both + "merge: {min_bytes: 1MiB}\n";
  e = spawn({"build", "-c", writeConfig(c, bigMerge).string()}, kTmp / "C2m.log");
  ASSERT_EQ(e.code, 0) << slurp(kTmp / "C2m.log");
  log = slurp(kTmp / "C2m.log");
  EXPECT_EQ(redone(log, "lod"), -1) << log;
  EXPECT_EQ(redone(log, "export"), long(exports2)) << log;
  checkStore(c, &exports);
  EXPECT_LT(exports, exports2) << "merged tiles replace several nodes";
  EXPECT_EQ(hashOutput(c).size(), exports + 1) << "stale content files of unmerged nodes are removed";

  // The content format changes (glb -> b3dm): every node is exported again and the old .glb
  // files must not be left behind.
  const std::string b3dm = "export: {draco_speed: 3, b3dm: true}\nlod: {target_ratio: 0.3}\n";
  e = spawn({"build", "-c", writeConfig(c, b3dm).string()}, kTmp / "C3.log");
  ASSERT_EQ(e.code, 0) << slurp(kTmp / "C3.log");
  log = slurp(kTmp / "C3.log");
  EXPECT_EQ(redone(log, "lod"), -1) << log;
  EXPECT_EQ(redone(log, "export"), long(exports)) << log;
  checkStore(c, &exports);

  // A rerun with the same config redoes nothing and says nothing about config changes.
  e = spawn({"build", "-c", writeConfig(c, b3dm).string()}, kTmp / "C4.log");
  ASSERT_EQ(e.code, 0) << slurp(kTmp / "C4.log");
  log = slurp(kTmp / "C4.log");
  EXPECT_EQ(log.find("config changed"), std::string::npos) << log;
  rep = readJson(c / "report.json");
  for (const auto& st : rep["stages"]) EXPECT_EQ(st["items"], 0) << st.dump();

  // D: a fresh build with the changed options; C must equal it byte for byte.
  e = spawn({"build", "-c", writeConfig(d, b3dm).string()}, kTmp / "D.log");
  ASSERT_EQ(e.code, 0) << slurp(kTmp / "D.log");
  const auto hc = hashOutput(c), hd = hashOutput(d);
  const std::string diff = diffOutputs(hd, hc);
  EXPECT_TRUE(diff.empty()) << "rebuilt output differs from a fresh build with the new options:\n" << diff;
  EXPECT_EQ(hc.size(), exports + 1) << "one content file per output tile plus tileset.json";
  checkStore(c);
  EXPECT_TRUE(tmpFiles(c).empty());
}
