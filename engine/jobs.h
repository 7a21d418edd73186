// A city built as subtree jobs (issue 9): plan, build a part, merge the parts.
//
//   plan    cuts the quadtree at a level with at least N subtrees, assigns the subtrees to N jobs
//           balanced by input bytes (greedy largest-first), writes manifest.json and a Slurm array
//           script (citylod.sbatch), a merge script (merge.sbatch) and submit.sh (both, the merge
//           queued after the array).
//   part    `build-job`: ingest + lod of the tiles under the job's subtree roots only, into the
//           job's own store (runBuild with a BuildScope); resumable like any build. On success the
//           part's store gets the meta record "job.complete" (job id, config hash, roots).
//   merge   `merge-jobs`: refuses while a part is missing, unfinished, or built with another config
//           hash (names which); copies the parts' nodes (meshes, textures, completion records) into
//           the final store (parts opened read-only), then runs the whole build there: every
//           ingest and subtree lod is found done, so only the levels above the cut are built, then
//           the merge pass and export of the whole tree. The result equals a single-machine build
//           of the same config (tests/jobs).
// Colour balancing (`colour` in the pipeline) is global: plan ingests every tile once, samples
// every border and solves the tile graph (colour.plan beside the manifest); each part balances
// its own leaves with the plan's graph and border samples, as a single build would.
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <spdlog/logger.h>

#include "engine/config.h"
#include "engine/core/tile_key.h"
#include "engine/pipeline.h"
#include "storage/tile_store.h"

namespace citylod::jobs {

/// A plan, part or merge that cannot go on as asked (exit 2): the message says why.
class JobsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A subtree: a root key and the input tiles under it.
struct Subtree {
  TileKey root;
  std::vector<std::string> tiles;  ///< tile names (SourceRecord::name)
  std::uint64_t inputBytes = 0;
};

struct JobPart {
  int id = 0;
  std::vector<Subtree> subtrees;  ///< depth-first order of the roots
  std::uint64_t inputBytes = 0;
  std::size_t tiles = 0;
  std::string output;  ///< the part's folder (report, resolved config)
  std::string store;   ///< the part's LMDB store
  std::vector<TileKey> roots() const;
};

struct Manifest {
  std::string dir;             ///< the plan's folder (absolute)
  std::string config;          ///< the config file (absolute)
  std::string configHash;      ///< jobConfigHash of the config at plan time
  std::string input;
  std::string output;          ///< the merged tileset's folder (the config's output)
  int cutLevel = 0;
  int leafLevel = 0;
  std::size_t tiles = 0;
  std::uint64_t inputBytes = 0;
  std::vector<std::string> allTiles;  ///< every input tile name at plan time (sorted)
  /// With colour balancing: the plan's colour solution (ColourGlobal, engine/colour_phase.h),
  /// a file in `dir`, and the FNV-1a hash of its bytes. Empty without colour.
  std::string colourPlan, colourPlanHash;
  /// With stitching (stitch.enabled): the plan's stitch records (StitchGlobal,
  /// engine/stitch_phase.h), a file in `dir`, and its hash. Empty without stitching.
  std::string stitchPlan, stitchPlanHash;
  std::vector<JobPart> jobs;
};

/// What the parts' outputs depend on: input, ingest, lod (and colour) options, the pipeline.
/// Budget, output folder, export and merge options are not in it (they may differ per job, or
/// only matter to the merge step).
std::string jobConfigHash(const RunConfig& config);

/// The cut: the level, and the subtrees there (a tile above the level is its own subtree).
struct Cut {
  int level = 0;
  std::vector<Subtree> subtrees;  ///< depth-first order
};
/// The subtrees of `plan`'s tiles cut at `level`.
Cut cutAt(const IngestPlan& plan, int level);
/// Subtrees assigned to `jobs` jobs, largest input first onto the least loaded job (ties: lower
/// id). Every job gets at least one subtree when there are enough.
std::vector<std::vector<Subtree>> assignJobs(const std::vector<Subtree>& subtrees, int jobs);
/// The cost model of a cut (relative units, per input byte): ingesting a tile costs
/// `ingestWeight`, building a level from its children costs the children's size, and each level
/// up is `lodRatio` the size of the one below (lod.target_ratio). A job costs its subtrees'
/// ingest and the lod levels below the cut; the merge the lod levels above it (export and the
/// copy are the same for every cut). Measured on production5 with `texture: rebuild`: ingest
/// 9 s, lod of the level above the leaves 44 s, of the two above that 10 s: weight 0.2, ratio
/// about 0.25. With `lod` false (no lod stage) only ingest counts.
struct CostModel {
  double ingestWeight = 0.2;
  double lodRatio = 0.25;
  bool lod = true;
};
struct CutEstimate {
  double largestJob = 0;  ///< cost of the most expensive job
  double merge = 0;       ///< cost of the levels above the cut
  double single = 0;      ///< cost of the whole build on one machine
  double makespan() const { return largestJob + merge; }
};
CutEstimate estimateCut(const IngestPlan& plan, int level, int jobs, const CostModel& model);
/// The cut level for `jobs` jobs: of the levels with at least `jobs` subtrees, the one with the
/// smallest estimated makespan (largest job + merge), the shallowest among equals. JobsError when
/// even the leaves are fewer than `jobs`.
int chooseCutLevel(const IngestPlan& plan, int jobs, const CostModel& model = {});

struct SlurmOptions {
  unsigned cpusPerTask = 0;    ///< 0: budget.threads, or 4 when that is 0 (all cores)
  std::string mem;             ///< "" : budget.memory + 1 GiB (peak RSS stays below on production5)
  std::string time;            ///< "" : no --time line (the partition's default)
  std::string partition, account;
  unsigned maxParallel = 0;    ///< >0: at most this many array tasks at once (--array=0-N%M)
  std::string citylod;         ///< the CLI to run; "" : this executable
};

struct PlanOptions {
  int jobs = 0;
  std::string outDir;
  int cutLevel = -1;  ///< -1: chooseCutLevel
  SlurmOptions slurm;
};

/// Plans `configPath` into options.outDir: manifest.json, citylod.sbatch, merge.sbatch,
/// submit.sh, logs/ (and colour.plan with colour balancing). Returns the manifest. JobsError for
/// too few tiles.
Manifest planJobs(const std::string& configPath, const PlanOptions& options, spdlog::logger& log);

/// Manifest JSON text and back (JobsError naming the file on a bad one).
std::string manifestJson(const Manifest& m);
Manifest readManifest(const std::string& path);

/// The Slurm array script and the merge script of a manifest.
std::string slurmArrayScript(const Manifest& m, const SlurmOptions& o, const RunConfig& cfg);
std::string slurmMergeScript(const Manifest& m, const SlurmOptions& o, const RunConfig& cfg);

/// The config of the manifest (or `configPath` when given), checked against the manifest's hash.
RunConfig loadJobConfig(const Manifest& m, const std::string& configPath);

/// Builds part `job` of the manifest (ingest + lod under its roots) into its store; marks it
/// complete. JobsError: no such job, config changed since plan.
BuildSummary buildPart(const RunConfig& config, const Manifest& m, int job, std::shared_ptr<spdlog::logger> log);

/// Empty when every part is complete and built with the manifest's config hash and roots; else
/// one line per part that is not ("job 2: missing (no store at ...)").
std::vector<std::string> checkParts(const Manifest& m);

/// Merges the parts into `config`'s output (store and tileset). JobsError when checkParts finds
/// a problem (all of them in the message) or the input changed since plan.
BuildSummary mergeParts(const RunConfig& config, const Manifest& m, std::shared_ptr<spdlog::logger> log);

}  // namespace citylod::jobs
