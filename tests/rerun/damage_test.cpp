// Damage between two runs (issue 22 item 4): records that check themselves.
//   - data.mdb overwritten (4, 16, 64 KiB of random bytes or zeros, at offsets spread over the
//     file, page-aligned or not) or truncated: the rerun ends with exit 0 and a fresh build's
//     output (the damage hit nothing in use) or exit 3 naming the damaged place and the store;
//     `--repair` then ends with exit 0 in a fresh build's output, byte for byte; no run ever ends
//     by a signal (the child's wait status is checked).
//   - an output glb truncated, one overwritten and one deleted: the rerun exports those three
//     again (and nothing else) and the folder equals a fresh build's.
// A synthetic city of 3 x 2 tiles (128-pixel atlases, 32 ground cells): a build takes under a
// second, a rerun a fraction of one.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/common/output_hash.h"
#include "tests/common/run_command.h"

namespace fs = std::filesystem;

namespace {

using citylod::test_support::diffOutputs;
using citylod::test_support::hashOutput;

const fs::path kTmp = fs::path(CITYLOD_TEST_TMP) / ("damage-" + std::to_string(::getpid()));
const fs::path kBin = fs::path(CITYLOD_BIN_DIR) / "citylod";

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

struct Outcome {
  int status = 0;  ///< the raw wait status
  std::string log;
  bool signalled() const { return WIFSIGNALED(status); }
  int code() const { return WIFEXITED(status) ? WEXITSTATUS(status) : -1; }
  std::string describe() const {
    return WIFSIGNALED(status) ? "killed by signal " + std::to_string(WTERMSIG(status)) : "exit " + std::to_string(code());
  }
};

Outcome citylod(const std::vector<std::string>& args, const std::string& name) {
  const fs::path log = kTmp / (name + ".log");
  Outcome r;
  const pid_t pid = citylod::test_support::startProcess(kBin, args, log);
  if (pid <= 0 || waitpid(pid, &r.status, 0) != pid) r.status = -1;
  r.log = slurp(log);
  return r;
}

Outcome build(const fs::path& out, const std::string& name, bool repair = false) {
  std::vector<std::string> args{"build", (kTmp / "city").string(), out.string(), "--threads", "2", "--memory", "512MiB"};
  if (repair) args.push_back("--repair");
  return citylod(args, name);
}

long items(const fs::path& out, const std::string& stage) {
  std::ifstream in(out / "report.json");
  const auto r = nlohmann::json::parse(in);
  for (const auto& s : r["stages"])
    if (s["name"] == stage) return s["items"].get<long>();
  return -1;
}

void overwrite(const fs::path& file, std::uintmax_t offset, std::size_t bytes, bool zeros, unsigned seed) {
  std::mt19937 rng(seed);
  std::string b(bytes, '\0');
  if (!zeros)
    for (auto& c : b) c = char(rng());
  std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
  ASSERT_TRUE(f) << file;
  f.seekp(std::streamoff(offset));
  f.write(b.data(), std::streamsize(b.size()));
}

class Damage : public ::testing::Test {
 protected:
  void SetUp() override {
    fs::remove_all(kTmp);
    fs::create_directories(kTmp);
    const Outcome s = citylod({"synth", (kTmp / "city").string(), "--tiles-x", "3", "--tiles-y", "2", "--seed", "5",
                           "--texture-size", "128", "--ground-cells", "32"},
                          "synth");
    ASSERT_EQ(s.code(), 0) << s.log;
    const Outcome f = build(fresh_, "fresh");
    ASSERT_EQ(f.code(), 0) << f.log;
    want_ = hashOutput(fresh_);
    ASSERT_TRUE(want_.count("tileset.json"));
    storeBytes_ = fs::file_size(fresh_ / ".store" / "data.mdb");
    ASSERT_GT(storeBytes_, std::uintmax_t(256) << 10) << "the store should span many pages";
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(kTmp);
  }

  /// A copy of the fresh build damaged by `damage(data.mdb)`: the rerun ends in a fresh build's
  /// output or exit 3 naming the store; --repair ends in a fresh build's output; a last rerun
  /// finds the repaired store whole and does nothing.
  void expectNamedOrRepaired(const std::string& name, const std::function<void(const fs::path&)>& damage) {
    SCOPED_TRACE(name);
    const fs::path out = kTmp / name;
    fs::remove_all(out);
    fs::copy(fresh_, out, fs::copy_options::recursive);
    damage(out / ".store" / "data.mdb");
    const Outcome r = build(out, name + "-rerun");
    ASSERT_FALSE(r.signalled()) << name << ": the rerun on a damaged store was " << r.describe() << "\n" << r.log;
    if (r.code() == 0) {
      EXPECT_EQ(diffOutputs(want_, hashOutput(out)), "") << name << ": exit 0 but not a fresh build's output";
    } else {
      EXPECT_EQ(r.code(), 3) << name << ": a damaged store is the environment giving out\n" << r.log;
      EXPECT_NE(r.log.find("store damaged at "), std::string::npos) << r.log;
      EXPECT_NE(r.log.find((out / ".store").string()), std::string::npos) << "names the store:\n" << r.log;
      EXPECT_NE(r.log.find("rerun with --repair"), std::string::npos) << r.log;
    }
    const Outcome fix = build(out, name + "-repair", /*repair=*/true);
    ASSERT_FALSE(fix.signalled()) << name << ": --repair was " << fix.describe() << "\n" << fix.log;
    ASSERT_EQ(fix.code(), 0) << name << ": --repair\n" << fix.log;
    EXPECT_EQ(diffOutputs(want_, hashOutput(out)), "") << name << ": --repair is not a fresh build's output\n" << fix.log;
    EXPECT_FALSE(fs::exists(out / ".store.repair"));
    const Outcome again = build(out, name + "-again");
    ASSERT_EQ(again.code(), 0) << name << ": the repaired store does not read whole\n" << again.log;
    EXPECT_EQ(items(out, "ingest") + items(out, "lod") + items(out, "export"), 0) << "nothing is left to redo";
  }

  void expectOverwrites(std::size_t chunk, const std::vector<std::pair<double, bool>>& where) {
    for (const auto& [fraction, zeroed] : where) {
      const bool zeros = zeroed;  // (clang 14 cannot capture a structured binding)
      const std::uintmax_t off = std::min<std::uintmax_t>(std::uintmax_t(fraction * double(storeBytes_)), storeBytes_ - chunk);
      expectNamedOrRepaired("w" + std::to_string(chunk >> 10) + "k-at-" + std::to_string(off) + (zeros ? "-zeros" : ""),
                            [&](const fs::path& f) { overwrite(f, off, chunk, zeros, unsigned(off)); });
    }
  }

  fs::path fresh_ = kTmp / "fresh";
  citylod::test_support::OutputHashes want_;
  std::uintmax_t storeBytes_ = 0;
};

}  // namespace

// 0.0: both meta pages; the others spread over the data (not page-aligned where 4096 does not
// divide the offset).
TEST_F(Damage, StoreOverwrittenWith4KiB) { expectOverwrites(4u << 10, {{0.0, false}, {0.37, false}, {0.81, false}}); }

TEST_F(Damage, StoreOverwrittenWith16KiB) {
  expectOverwrites(16u << 10, {{0.006, false}, {0.5, false}, {0.93, true}});
}

TEST_F(Damage, StoreOverwrittenWith64KiB) {
  expectOverwrites(64u << 10, {{0.12, true}, {0.66, false}, {1.0, false}});
}

TEST_F(Damage, StoreTruncated) {
  for (const double fraction : {0.5, 0.997, 0.001}) {
    const auto size = std::uintmax_t(fraction * double(storeBytes_));
    expectNamedOrRepaired("cut-to-" + std::to_string(size), [&](const fs::path& f) { fs::resize_file(f, size); });
  }
}

TEST_F(Damage, OutputGlbTruncatedOverwrittenOrDeletedIsExportedAgain) {
  // Built here (a copy elsewhere would export again anyway: the output path is in the export hash).
  const fs::path out = kTmp / "out";
  ASSERT_EQ(build(out, "first").code(), 0);
  {
    const Outcome r = build(out, "intact");
    ASSERT_EQ(r.code(), 0) << r.log;
    EXPECT_EQ(items(out, "export"), 0) << "intact output files are verified, not exported again";
  }
  std::vector<fs::path> glbs;
  for (const auto& e : fs::recursive_directory_iterator(out / "tiles"))
    if (e.path().extension() == ".glb") glbs.push_back(e.path());
  std::sort(glbs.begin(), glbs.end());
  ASSERT_GE(glbs.size(), 4u);
  fs::resize_file(glbs[0], fs::file_size(glbs[0]) / 2);                     // truncated
  overwrite(glbs[1], fs::file_size(glbs[1]) / 2, 64, /*zeros=*/false, 7);  // same size, other bytes
  fs::remove(glbs[2]);                                                     // missing
  const Outcome r = build(out, "glb-rerun");
  ASSERT_FALSE(r.signalled()) << r.describe();
  ASSERT_EQ(r.code(), 0) << r.log;
  EXPECT_EQ(items(out, "export"), 3) << "exactly the three damaged files are exported again";
  EXPECT_EQ(items(out, "ingest") + items(out, "lod"), 0);
  EXPECT_EQ(diffOutputs(want_, hashOutput(out)), "");
}
