// Subtree jobs: see jobs.h.
#include "engine/jobs.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include <unistd.h>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "engine/colour_phase.h"
#include "engine/core/record_io.h"
#include "engine/stitch_phase.h"
#include "stages/ingest/ingest.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod::jobs {

namespace {

using record::fnvHex;

std::string readText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void writeText(const fs::path& path, const std::string& text, bool executable = false) {
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream o(tmp, std::ios::binary | std::ios::trunc);
    o << text;
    o.close();
    if (!o) throw std::runtime_error(tmp.string() + ": cannot write");
  }
  fs::rename(tmp, path);
  if (executable)
    fs::permissions(path, fs::perms::owner_exec | fs::perms::group_exec | fs::perms::others_exec, fs::perm_options::add);
}

/// A path single-quoted for bash.
std::string shq(const std::string& s) {
  std::string o = "'";
  for (char ch : s) o += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
  return o + "'";
}

json keyJson(const TileKey& k) { return json::array({k.level, k.x, k.y}); }
TileKey keyFrom(const json& j) {
  if (!j.is_array() || j.size() != 3) throw JobsError("a subtree root must be [level, x, y]");
  TileKey k;
  k.level = j[0].get<std::uint8_t>();
  k.x = j[1].get<std::uint32_t>();
  k.y = j[2].get<std::uint32_t>();
  if (k.level > TileKey::kMaxLevel) throw JobsError("subtree root level out of range");
  return k;
}

bool under(const TileKey& k, const TileKey& root) {
  return k.level >= root.level && (k.x >> (k.level - root.level)) == root.x && (k.y >> (k.level - root.level)) == root.y;
}

std::string selfExe() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("citylod") : p.string();
}

/// The largest job's bytes over the mean (1 = perfect).
double imbalance(const std::vector<std::vector<Subtree>>& jobs) {
  std::uint64_t total = 0, largest = 0;
  for (const auto& j : jobs) {
    std::uint64_t b = 0;
    for (const auto& s : j) b += s.inputBytes;
    total += b;
    largest = std::max(largest, b);
  }
  if (total == 0 || jobs.empty()) return 1.0;
  return double(largest) / (double(total) / double(jobs.size()));
}

constexpr const char* kCompleteMeta = "job.complete";

/// A plan file of the manifest, checked against the manifest's hash.
std::string loadPlanFile(const Manifest& m, const std::string& file, const std::string& hash, const char* what) {
  const std::string path = (fs::path(m.dir) / file).string();
  if (!fs::is_regular_file(path)) throw JobsError(path + ": the " + what + " is missing (plan again)");
  std::string bytes = readText(path);
  if (fnvHex(bytes) != hash)
    throw JobsError(path + ": the " + what + "'s hash differs from the manifest's (changed since plan: plan again)");
  return bytes;
}
ColourGlobal loadColourPlan(const Manifest& m) {
  auto g = decodeColourGlobal(loadPlanFile(m, m.colourPlan, m.colourPlanHash, "colour plan"));
  if (!g) throw JobsError(m.colourPlan + ": the colour plan is unreadable (truncated or not a colour plan: plan again)");
  return std::move(*g);
}
StitchGlobal loadStitchPlan(const Manifest& m) {
  auto g = decodeStitchGlobal(loadPlanFile(m, m.stitchPlan, m.stitchPlanHash, "stitch plan"));
  if (!g) throw JobsError(m.stitchPlan + ": the stitch plan is unreadable (truncated or not a stitch plan: plan again)");
  return std::move(*g);
}

}  // namespace

std::vector<TileKey> JobPart::roots() const {
  std::vector<TileKey> r;
  for (const auto& s : subtrees) r.push_back(s.root);
  return r;
}

std::string jobConfigHash(const RunConfig& c) {
  std::string p;
  for (const auto& s : c.pipeline) p += s + ",";
  return fnvHex("jobs-v1;" + stageConfigHash(c, "lod") + ";pipeline=" + p);
}

Cut cutAt(const IngestPlan& plan, int level) {
  std::map<std::array<std::uint8_t, 9>, Subtree> byKey;  // depth-first order
  for (const auto& s : plan.sources) {
    TileKey r = s.key;
    while (r.level > level) r = r.parent();
    auto& st = byKey[r.encode()];
    st.root = r;
    st.tiles.push_back(s.name);
    st.inputBytes += s.inputBytes;
  }
  Cut c;
  c.level = level;
  for (auto& [k, s] : byKey) {
    std::sort(s.tiles.begin(), s.tiles.end());
    c.subtrees.push_back(std::move(s));
  }
  return c;
}

std::vector<std::vector<Subtree>> assignJobs(const std::vector<Subtree>& subtrees, int jobs) {
  std::vector<std::vector<Subtree>> out(std::size_t(std::max(jobs, 1)));
  std::vector<std::uint64_t> load(out.size(), 0);
  std::vector<std::size_t> order(subtrees.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  // Largest first; equal sizes in depth-first order (stable).
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return subtrees[a].inputBytes > subtrees[b].inputBytes; });
  for (std::size_t i : order) {
    // The least loaded job; among equal loads an empty one first, then the lowest id.
    std::size_t best = 0;
    for (std::size_t j = 1; j < out.size(); ++j)
      if (load[j] < load[best] || (load[j] == load[best] && out[j].size() < out[best].size())) best = j;
    out[best].push_back(subtrees[i]);
    load[best] += subtrees[i].inputBytes;
  }
  for (auto& j : out)
    std::sort(j.begin(), j.end(), [](const Subtree& a, const Subtree& b) { return depthFirstLess(a.root, b.root); });
  return out;
}

namespace {

/// Cost of one tile at level `s` in a subtree cut at `level`: its ingest and its share of the lod
/// levels from s-1 up to the cut (job), and of the levels above the cut (merge).
void tileCost(int s, int level, double bytes, const CostModel& m, double& job, double& merge) {
  job = bytes * m.ingestWeight;
  merge = 0;
  if (!m.lod) return;
  // The level j (< s) is built from children of size bytes * ratio^(s-1-j).
  for (int j = s - 1; j >= 0; --j) {
    const double c = bytes * std::pow(m.lodRatio, double(s - 1 - j));
    (j >= level ? job : merge) += c;
  }
}

}  // namespace

CutEstimate estimateCut(const IngestPlan& plan, int level, int jobs, const CostModel& model) {
  CutEstimate e;
  const Cut c = cutAt(plan, level);
  std::map<TileKey, double> subtreeCost;
  for (const auto& s : plan.sources) {
    TileKey r = s.key;
    while (r.level > level) r = r.parent();
    double job = 0, merge = 0;
    tileCost(s.key.level, level, double(s.inputBytes), model, job, merge);
    subtreeCost[r] += job;
    e.merge += merge;
    e.single += job + merge;
  }
  // The assignment balances bytes; the estimate is in cost units of the same subtrees.
  for (const auto& j : assignJobs(c.subtrees, jobs)) {
    double cost = 0;
    for (const auto& st : j) cost += subtreeCost[st.root];
    e.largestJob = std::max(e.largestJob, cost);
  }
  return e;
}

int chooseCutLevel(const IngestPlan& plan, int jobs, const CostModel& model) {
  int deepest = 0;
  for (const auto& s : plan.sources) deepest = std::max(deepest, int(s.key.level));
  int best = -1;
  double bestCost = 0;
  for (int level = 0; level <= deepest; ++level) {
    if (int(cutAt(plan, level).subtrees.size()) < jobs) continue;
    const double cost = estimateCut(plan, level, jobs, model).makespan();
    if (best < 0 || cost < bestCost * (1 - 1e-9)) {
      best = level;
      bestCost = cost;
    }
  }
  if (best < 0)
    throw JobsError("the input has " + std::to_string(plan.sources.size()) + " tiles: at most that many jobs (asked for " +
                    std::to_string(jobs) + ")");
  return best;
}

std::string manifestJson(const Manifest& m) {
  json j;
  j["format"] = "citylod-jobs";
  j["version"] = 1;
  j["config"] = m.config;
  j["config_hash"] = m.configHash;
  j["input"] = m.input;
  j["output"] = m.output;
  j["cut_level"] = m.cutLevel;
  j["leaf_level"] = m.leafLevel;
  j["tiles"] = m.tiles;
  j["input_bytes"] = m.inputBytes;
  j["balance"] = "input_bytes";
  j["all_tiles"] = m.allTiles;
  j["colour_plan"] = m.colourPlan.empty() ? json() : json{{"file", m.colourPlan}, {"hash", m.colourPlanHash}};
  j["stitch_plan"] = m.stitchPlan.empty() ? json() : json{{"file", m.stitchPlan}, {"hash", m.stitchPlanHash}};
  json jobs = json::array();
  for (const auto& p : m.jobs) {
    json jp;
    jp["id"] = p.id;
    jp["tiles"] = p.tiles;
    jp["input_bytes"] = p.inputBytes;
    jp["output"] = p.output;
    jp["store"] = p.store;
    json subs = json::array();
    for (const auto& s : p.subtrees)
      subs.push_back({{"root", keyJson(s.root)}, {"name", s.root.name()}, {"tiles", s.tiles}, {"input_bytes", s.inputBytes}});
    jp["subtrees"] = subs;
    jobs.push_back(jp);
  }
  j["jobs"] = jobs;
  return j.dump(2) + "\n";
}

Manifest readManifest(const std::string& path) {
  json j;
  try {
    j = json::parse(readText(path));
  } catch (const std::exception& e) {
    throw JobsError(path + ": not a job manifest (" + e.what() + ")");
  }
  if (!j.is_object() || j.value("format", "") != "citylod-jobs")
    throw JobsError(path + ": not a job manifest (no \"format\": \"citylod-jobs\")");
  if (j.value("version", 0) != 1) throw JobsError(path + ": manifest version " + j.value("version", json()).dump() + " not supported (1)");
  Manifest m;
  try {
    m.dir = fs::absolute(fs::path(path)).parent_path().string();
    m.config = j.at("config").get<std::string>();
    m.configHash = j.at("config_hash").get<std::string>();
    m.input = j.at("input").get<std::string>();
    m.output = j.at("output").get<std::string>();
    m.cutLevel = j.at("cut_level").get<int>();
    m.leafLevel = j.at("leaf_level").get<int>();
    m.tiles = j.at("tiles").get<std::size_t>();
    m.inputBytes = j.at("input_bytes").get<std::uint64_t>();
    m.allTiles = j.at("all_tiles").get<std::vector<std::string>>();
    for (const char* name : {"colour_plan", "stitch_plan"}) {
      if (!j.contains(name) || j[name].is_null()) continue;
      std::string& file = std::string(name) == "colour_plan" ? m.colourPlan : m.stitchPlan;
      std::string& hash = std::string(name) == "colour_plan" ? m.colourPlanHash : m.stitchPlanHash;
      file = j[name].at("file").get<std::string>();
      hash = j[name].at("hash").get<std::string>();
      if (file.empty() || fs::path(file).is_absolute() || file.find("..") != std::string::npos)
        throw JobsError(path + ": " + name + ".file must be a file name in the plan's folder");
    }
    for (const auto& jp : j.at("jobs")) {
      JobPart p;
      p.id = jp.at("id").get<int>();
      p.tiles = jp.at("tiles").get<std::size_t>();
      p.inputBytes = jp.at("input_bytes").get<std::uint64_t>();
      p.output = jp.at("output").get<std::string>();
      p.store = jp.at("store").get<std::string>();
      for (const auto& js : jp.at("subtrees")) {
        Subtree s;
        s.root = keyFrom(js.at("root"));
        s.tiles = js.at("tiles").get<std::vector<std::string>>();
        s.inputBytes = js.at("input_bytes").get<std::uint64_t>();
        p.subtrees.push_back(std::move(s));
      }
      if (p.id != int(m.jobs.size())) throw JobsError("job ids must be 0, 1, ... in order");
      m.jobs.push_back(std::move(p));
    }
  } catch (const JobsError& e) {
    throw JobsError(path + ": " + e.what());
  } catch (const std::exception& e) {
    throw JobsError(path + ": bad job manifest: " + e.what());
  }
  if (m.jobs.empty()) throw JobsError(path + ": the manifest has no jobs");
  return m;
}

namespace {

std::string sbatchHeader(const std::string& name, const SlurmOptions& o, const RunConfig& cfg) {
  const unsigned cpus = o.cpusPerTask ? o.cpusPerTask : (cfg.budget.threads ? cfg.budget.threads : 4u);
  std::string mem = o.mem;
  if (mem.empty()) mem = std::to_string((cfg.budget.memoryBytes >> 20) + 1024) + "M";
  std::string h;
  h += "#SBATCH --job-name=" + name + "\n";
  h += "#SBATCH --ntasks=1\n";
  h += "#SBATCH --cpus-per-task=" + std::to_string(cpus) + "\n";
  h += "#SBATCH --mem=" + mem + "\n";
  if (!o.time.empty()) h += "#SBATCH --time=" + o.time + "\n";
  if (!o.partition.empty()) h += "#SBATCH --partition=" + o.partition + "\n";
  if (!o.account.empty()) h += "#SBATCH --account=" + o.account + "\n";
  h += "#SBATCH --requeue\n";
  h += "#SBATCH --open-mode=append\n";
  return h;
}

}  // namespace

std::string slurmArrayScript(const Manifest& m, const SlurmOptions& o, const RunConfig& cfg) {
  const std::string exe = o.citylod.empty() ? selfExe() : o.citylod;
  const fs::path dir(m.dir);
  std::string s = "#!/bin/bash\n";
  s += "# citylod subtree jobs: " + std::to_string(m.jobs.size()) + " parts of " + m.input + "\n";
  s += "# (cut at quadtree level " + std::to_string(m.cutLevel) + ", manifest " + (dir / "manifest.json").string() + ").\n";
  s += "# Submit: sbatch " + (dir / "citylod.sbatch").string() + "   (or " + (dir / "submit.sh").string() +
       ", which also queues the merge)\n";
  s += "# A killed or failed task is requeued (or rerun by hand) and resumes from its own store.\n";
  s += "# When all parts are done: citylod merge-jobs " + (dir / "manifest.json").string() + "\n";
  s += "#SBATCH --array=0-" + std::to_string(m.jobs.size() - 1) + (o.maxParallel ? "%" + std::to_string(o.maxParallel) : "") + "\n";
  s += sbatchHeader("citylod-parts", o, cfg);
  s += "#SBATCH --output=" + (dir / "logs" / "part-%a.log").string() + "\n";
  s += "set -euo pipefail\n";
  s += "echo \"== $(date -u +%FT%TZ) part ${SLURM_ARRAY_TASK_ID} on $(hostname) (restart ${SLURM_RESTART_COUNT:-0})\"\n";
  s += "exec " + shq(exe) + " build-job --config " + shq(m.config) + " --manifest " + shq((dir / "manifest.json").string()) +
       " --job \"${SLURM_ARRAY_TASK_ID}\" --threads \"${SLURM_CPUS_PER_TASK:-0}\"\n";
  return s;
}

std::string slurmMergeScript(const Manifest& m, const SlurmOptions& o, const RunConfig& cfg) {
  const std::string exe = o.citylod.empty() ? selfExe() : o.citylod;
  const fs::path dir(m.dir);
  std::string s = "#!/bin/bash\n";
  s += "# citylod: merge the " + std::to_string(m.jobs.size()) + " parts of " + (dir / "manifest.json").string() +
       " into " + m.output + "\n";
  s += "# (refuses, naming them, while parts are missing or built with another config).\n";
  s += sbatchHeader("citylod-merge", o, cfg);
  s += "#SBATCH --output=" + (dir / "logs" / "merge.log").string() + "\n";
  s += "set -euo pipefail\n";
  s += "exec " + shq(exe) + " merge-jobs " + shq((dir / "manifest.json").string()) +
       " --threads \"${SLURM_CPUS_PER_TASK:-0}\"\n";
  return s;
}

Manifest planJobs(const std::string& configPath, const PlanOptions& o, spdlog::logger& log) {
  if (o.jobs < 1) throw JobsError("--jobs must be at least 1");
  const RunConfig cfg = loadConfig(configPath);
  const IngestPlan plan = planInput(cfg.input, cfg.ingest);
  if (plan.sources.empty())
    throw JobsError(cfg.input + ": no input tiles found" + (plan.diagnostics.items.empty() ? "" : "\n" + plan.diagnostics.summary()));
  CostModel model;
  model.lodRatio = cfg.lod.targetRatio;
  model.lod = cfg.runs("lod");
  const int level = o.cutLevel >= 0 ? o.cutLevel : chooseCutLevel(plan, o.jobs, model);
  const Cut cut = cutAt(plan, level);
  if (int(cut.subtrees.size()) < o.jobs)
    throw JobsError("cut level " + std::to_string(level) + " has " + std::to_string(cut.subtrees.size()) +
                    " subtrees, fewer than the " + std::to_string(o.jobs) + " jobs asked for");
  const auto assigned = assignJobs(cut.subtrees, o.jobs);

  const fs::path dir = fs::weakly_canonical(fs::absolute(o.outDir));
  fs::create_directories(dir / "logs");
  fs::create_directories(dir / "parts");
  Manifest m;
  m.dir = dir.string();
  m.config = fs::weakly_canonical(fs::absolute(configPath)).string();
  m.configHash = jobConfigHash(cfg);
  m.input = cfg.input;
  m.output = cfg.output;
  m.cutLevel = level;
  m.leafLevel = plan.frame.leafLevel;
  m.tiles = plan.sources.size();
  for (const auto& s : plan.sources) {
    m.inputBytes += s.inputBytes;
    m.allTiles.push_back(s.name);
  }
  std::sort(m.allTiles.begin(), m.allTiles.end());
  for (std::size_t j = 0; j < assigned.size(); ++j) {
    JobPart p;
    p.id = int(j);
    p.subtrees = assigned[j];
    for (const auto& s : p.subtrees) {
      p.inputBytes += s.inputBytes;
      p.tiles += s.tiles.size();
    }
    p.output = (dir / "parts" / ("job-" + std::to_string(j))).string();
    p.store = (fs::path(p.output) / ".store").string();
    m.jobs.push_back(std::move(p));
  }
  const bool colourGlobal = cfg.runs("colour") && cfg.colour.enabled;
  if (colourGlobal || cfg.stitch.enabled) {
    // Colour balancing is global (one graph solve over every tile border), and so are the
    // stitched borders (one common border per neighbour pair): the plan ingests every tile once,
    // stitches them, samples every border and solves the graph, so that each part applies the
    // edits and corrections a single-machine build would (no seam, no crack between jobs). The
    // plan's store is dropped afterwards (the parts ingest their own tiles); a killed plan
    // resumes from it.
    const fs::path cdir = dir / "colour-plan";
    RunConfig pc = cfg;
    pc.output = cdir.string();
    pc.store = (cdir / ".store").string();
    pc.report = (cdir / "report.json").string();
    pc.trace.clear();
    log.info("plan: {}: ingesting all {} tiles to do the global share once ({})",
             colourGlobal && cfg.stitch.enabled ? "stitching and colour balancing" : colourGlobal ? "colour balancing" : "stitching",
             plan.sources.size(), cdir.string());
    ColourGlobal g;
    StitchGlobal sg;
    BuildScope sc;
    if (colourGlobal) sc.colourPlanOut = &g;
    if (cfg.stitch.enabled) sc.stitchPlanOut = &sg;
    runBuild(pc, std::shared_ptr<spdlog::logger>(&log, [](spdlog::logger*) {}), sc);
    if (colourGlobal) {
      const std::string bytes = encodeColourGlobal(g);
      writeText(dir / "colour.plan", bytes);
      m.colourPlan = "colour.plan";
      m.colourPlanHash = fnvHex(bytes);
      log.info("plan: colour plan {} ({:.1f} MiB: {} tiles, {} borders)", (dir / "colour.plan").string(),
               double(bytes.size()) / 1048576.0, g.tiles.size(), g.borders.size());
    }
    if (cfg.stitch.enabled) {
      const std::string bytes = encodeStitchGlobal(sg);
      writeText(dir / "stitch.plan", bytes);
      m.stitchPlan = "stitch.plan";
      m.stitchPlanHash = fnvHex(bytes);
      log.info("plan: stitch plan {} ({:.1f} MiB: {} leaves, {} records)", (dir / "stitch.plan").string(),
               double(bytes.size()) / 1048576.0, sg.leaves.size(), sg.records.size());
    }
    std::error_code ec;
    fs::remove_all(cdir / ".store", ec);
  }
  writeText(dir / "manifest.json", manifestJson(m));
  writeText(dir / "citylod.sbatch", slurmArrayScript(m, o.slurm, cfg), true);
  writeText(dir / "merge.sbatch", slurmMergeScript(m, o.slurm, cfg), true);
  writeText(dir / "submit.sh",
            "#!/bin/bash\n# Queues the part array, then the merge once every part has ended (it refuses while one is "
            "missing).\nset -euo pipefail\njid=$(sbatch --parsable " +
                shq((dir / "citylod.sbatch").string()) + ")\necho \"parts: job ${jid}\"\nsbatch --dependency=afterany:${jid%%;*} " +
                shq((dir / "merge.sbatch").string()) + "\n",
            true);
  const CutEstimate est = estimateCut(plan, level, o.jobs, model);
  log.info("plan: {} tiles ({:.1f} MiB input), cut at level {} of {} ({} subtrees) into {} jobs, largest {:.2f}x the mean "
           "input; estimated wall (largest job + merge of the levels above) {:.0f}% of one machine's, export not counted",
           m.tiles, double(m.inputBytes) / 1048576.0, level, plan.frame.leafLevel, cut.subtrees.size(), o.jobs,
           imbalance(assigned), est.single > 0 ? 100.0 * est.makespan() / est.single : 100.0);
  for (const auto& p : m.jobs) {
    std::string roots;
    for (const auto& s : p.subtrees) roots += (roots.empty() ? "" : " ") + s.root.name();
    log.info("  job {}: {} tiles, {:.1f} MiB: {}", p.id, p.tiles, double(p.inputBytes) / 1048576.0, roots);
  }
  return m;
}

RunConfig loadJobConfig(const Manifest& m, const std::string& configPath) {
  const std::string path = configPath.empty() ? m.config : configPath;
  RunConfig cfg = loadConfig(path);
  const std::string h = jobConfigHash(cfg);
  if (h != m.configHash)
    throw JobsError(path + ": config hash " + h + " differs from the manifest's " + m.configHash +
                    " (the input, ingest, lod options or pipeline changed since plan): plan again");
  return cfg;
}

BuildSummary buildPart(const RunConfig& config, const Manifest& m, int job, std::shared_ptr<spdlog::logger> log) {
  if (job < 0 || job >= int(m.jobs.size()))
    throw JobsError("job " + std::to_string(job) + ": the manifest has jobs 0.." + std::to_string(m.jobs.size() - 1));
  if (jobConfigHash(config) != m.configHash) throw JobsError("the config's hash differs from the manifest's: plan again");
  const JobPart& p = m.jobs[std::size_t(job)];
  RunConfig cfg = config;
  cfg.output = p.output;
  cfg.store = p.store;
  cfg.report = (fs::path(p.output) / "report.json").string();
  if (!cfg.trace.empty()) cfg.trace = (fs::path(p.output) / "trace.json").string();
  {  // not complete until this run says so (a killed rerun must not look finished)
    fs::create_directories(cfg.store);
    TileStore::Options so;
    so.path = cfg.store;
    auto store = TileStore::open(so);
    if (store->read().getMeta(kCompleteMeta)) store->write([](WriteTxn& t) { t.putMeta(kCompleteMeta, ""); });
  }
  log->info("job {} of {}: {} tiles under {} subtree root(s) at level {}", job, m.jobs.size(), p.tiles, p.subtrees.size(),
            m.cutLevel);
  BuildScope scope;
  scope.roots = p.roots();
  std::optional<ColourGlobal> colour;
  if (!m.colourPlan.empty() && cfg.runs("colour")) {
    colour = loadColourPlan(m);
    scope.colour = &*colour;
  }
  std::optional<StitchGlobal> stitch;
  if (!m.stitchPlan.empty() && cfg.stitch.enabled) {
    stitch = loadStitchPlan(m);
    scope.stitch = &*stitch;
  }
  BuildSummary s = runBuild(cfg, log, scope);
  if (s.tiles != p.tiles)
    log->warn("job {}: {} tiles found under its roots, the manifest says {} (the input changed since plan?)", job, s.tiles,
              p.tiles);
  json mark = {{"job", job}, {"config_hash", m.configHash}, {"tiles", s.tiles}, {"failed_tiles", s.failedTiles}, {"ok", s.ok}};
  json roots = json::array();
  for (const auto& r : scope.roots) roots.push_back(keyJson(r));
  mark["roots"] = roots;
  TileStore::Options so;
  so.path = cfg.store;
  auto store = TileStore::open(so);
  store->write([&](WriteTxn& t) { t.putMeta(kCompleteMeta, mark.dump()); });
  return s;
}

std::vector<std::string> checkParts(const Manifest& m) {
  std::vector<std::string> problems;
  for (const auto& p : m.jobs) {
    const std::string name = "job " + std::to_string(p.id);
    if (!fs::is_directory(p.store) || !fs::exists(fs::path(p.store) / "data.mdb")) {
      problems.push_back(name + ": missing (no store at " + p.store + ")");
      continue;
    }
    try {
      TileStore::Options so;
      so.path = p.store;
      so.readOnly = true;
      auto store = TileStore::open(so);
      const auto mark = store->read().getMeta(kCompleteMeta);
      if (!mark || mark->empty()) {
        problems.push_back(name + ": not finished (running, killed or failed: run it again, it resumes)");
        continue;
      }
      const json j = json::parse(*mark);
      const std::string h = j.value("config_hash", "");
      if (h != m.configHash) {
        problems.push_back(name + ": built with config hash " + h + ", the manifest has " + m.configHash +
                           " (rebuild the part with the manifest's config)");
        continue;
      }
      std::vector<TileKey> roots;
      for (const auto& r : j.at("roots")) roots.push_back(keyFrom(r));
      if (roots != p.roots() || j.value("job", -1) != p.id)
        problems.push_back(name + ": its store holds another job's subtrees (job " + std::to_string(j.value("job", -1)) + ")");
    } catch (const std::exception& e) {
      problems.push_back(name + ": unreadable store " + p.store + " (" + e.what() + ")");
    }
  }
  return problems;
}

BuildSummary mergeParts(const RunConfig& config, const Manifest& m, std::shared_ptr<spdlog::logger> log) {
  if (jobConfigHash(config) != m.configHash) throw JobsError("the config's hash differs from the manifest's: plan again");
  const auto problems = checkParts(m);
  if (!problems.empty()) {
    std::string msg = "cannot merge: " + std::to_string(problems.size()) + " of " + std::to_string(m.jobs.size()) +
                      " parts not usable:";
    for (const auto& p : problems) msg += "\n  " + p;
    throw JobsError(msg);
  }
  {  // the input must be the one planned (else a part's roots may miss tiles)
    const IngestPlan plan = planInput(config.input, config.ingest);
    std::vector<std::string> names;
    for (const auto& s : plan.sources) names.push_back(s.name);
    std::sort(names.begin(), names.end());
    if (names != m.allTiles)
      throw JobsError("the input has changed since plan (" + std::to_string(names.size()) + " tiles now, " +
                      std::to_string(m.allTiles.size()) + " planned): plan again");
    // The parts must cover every tile once.
    std::set<std::string> covered;
    for (const auto& p : m.jobs)
      for (const auto& s : p.subtrees)
        for (const auto& t : s.tiles)
          if (!covered.insert(t).second) throw JobsError("tile " + t + " is in two parts of the manifest");
    if (covered.size() != names.size()) throw JobsError("the manifest's parts do not cover every input tile");
    for (const auto& s : plan.sources) {
      bool in = false;
      for (const auto& p : m.jobs)
        for (const auto& st : p.subtrees) in = in || under(s.key, st.root);
      if (!in) throw JobsError("tile " + s.name + " is under none of the parts' subtree roots: plan again");
    }
  }
  // Copy the parts into the final store: sources, nodes with meshes and textures, completion
  // and failure records. Nodes already copied with the same completion record are skipped (a
  // killed merge resumes).
  TileStore::Options so;
  so.path = config.store;
  fs::create_directories(config.store);
  std::size_t copied = 0, skipped = 0;
  std::uint64_t bytes = 0;
  const auto t0 = std::chrono::steady_clock::now();
  {
    auto dst = TileStore::open(so);
    for (const auto& p : m.jobs) {
      TileStore::Options po;
      po.path = p.store;
      po.readOnly = true;
      auto src = TileStore::open(po);
      auto txn = src->read();
      // Only what lies under the part's roots (a store reused from an older plan may hold more).
      const auto roots = p.roots();
      auto mine = [&](const TileKey& k) {
        return std::any_of(roots.begin(), roots.end(), [&](const TileKey& r) { return under(k, r); });
      };
      const auto sources = txn.listSources();
      const auto failures = txn.listFailures();
      dst->write([&](WriteTxn& t) {
        for (const auto& s : sources)
          if (mine(s.key)) t.putSource(s);
        for (const auto& [stage, key, msg] : failures)
          if (mine(key)) t.putFailure(stage, key, msg);
      });
      for (const auto& info : txn.listNodes()) {
        if (!mine(info.key)) continue;
        // A leaf's record is its ingest's, a parent's its lod's.
        const char* stage = "lod";
        auto done = txn.getDone("lod", info.key);
        if (!done) {
          stage = "ingest";
          done = txn.getDone("ingest", info.key);
        }
        if (!done) continue;  // unfinished (a failed parent's stand-in): built again by the merge
        {
          auto have = dst->read().getDone(stage, info.key);
          if (have && have->configHash == done->configHash && dst->read().getNode(info.key)) {
            ++skipped;
            continue;
          }
        }
        auto mesh = txn.getMesh(info.key, true);
        if (!mesh) continue;
        bytes += mesh->storedBytes();
        // A balanced (stitched) leaf brings its colour (stitch) records: original textures
        // (geometry) and completion records.
        auto colourRecords = colourLeafRecords(txn, info.key);
        for (auto& r : stitchLeafRecords(txn, info.key)) colourRecords.push_back(std::move(r));
        const auto colourDone = txn.getDone("colour", info.key);
        const auto stitchDone = txn.getDone("stitch", info.key);
        dst->write([&](WriteTxn& t) {
          t.putNode(info, *mesh);
          t.putDone(stage, info.key, *done);
          for (const auto& [k, v] : colourRecords) t.putMeta(k, v);
          if (colourDone) t.putDone("colour", info.key, *colourDone);
          if (stitchDone) t.putDone("stitch", info.key, *stitchDone);
        });
        ++copied;
      }
    }
  }
  log->info("merge-jobs: {} parts checked; {} nodes copied ({:.1f} MiB), {} already there, in {:.1f} s", m.jobs.size(), copied,
            double(bytes) / 1048576.0, skipped,
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  if (!m.colourPlan.empty() && config.runs("colour")) {
    // Every border's samples and the graph: the merged store's colour phase then finds every
    // leaf balanced (the parts' completion records) and changes nothing.
    auto dst = TileStore::open(so);
    importColourGlobal(*dst, loadColourPlan(m));
  }
  if (!m.stitchPlan.empty() && config.stitch.enabled) {  // likewise every side, pair and corner record
    auto dst = TileStore::open(so);
    importStitchGlobal(*dst, loadStitchPlan(m));
  }
  return runBuild(config, log);
}

}  // namespace citylod::jobs
