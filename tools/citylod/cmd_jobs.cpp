// `citylod build-job --manifest M --job K` and `citylod merge-jobs MANIFEST`: one part of a
// planned build (`citylod plan`), and the merge of all parts into one tileset (engine/jobs.h).
#include <spdlog/spdlog.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>

#include "engine/jobs.h"
#include "tools/citylod/commands.h"

namespace fs = std::filesystem;

namespace {

struct MergeArgs {
  std::string config, manifest, memory, output;
  unsigned threads = 0;
  bool verbose = false;
};

/// Runs `body` with the exit codes of `citylod build`: 2 refused (config, manifest, parts),
/// 3 the environment gave out (resumable).
template <class F>
int guarded(spdlog::logger& log, F&& body) {
  try {
    return body();
  } catch (const citylod::ConfigError& e) {
    log.error("{}", e.what());
    return 2;
  } catch (const citylod::jobs::JobsError& e) {
    log.error("{}", e.what());
    return 2;
  } catch (const citylod::StoreError& e) {
    log.error("store: {} (the run can be resumed once this is fixed)", e.what());
    return 3;
  } catch (const std::exception& e) {
    log.error("{}", e.what());
    return 3;
  }
}

void applyOverrides(citylod::RunConfig& cfg, const std::string& memory, unsigned threads) {
  if (!memory.empty()) cfg.budget.memoryBytes = citylod::parseByteSize(memory);
  if (threads) cfg.budget.threads = threads;
}

citylod::cli::Register regJob(
    "build-job", "build one part of a planned build (`citylod plan`): ingest (+ colour) + lod of its subtrees, into its own store",
    [](CLI::App& sub) -> citylod::cli::Action {
      auto a = std::make_shared<citylod::cli::BuildJobArgs>();
      sub.add_option("-c,--config", a->config, "run config (default: the manifest's; must have the planned hash)");
      sub.add_option("--manifest", a->manifest, "manifest.json written by citylod plan")->required()->check(CLI::ExistingFile);
      sub.add_option("--job", a->job, "job id 0..N-1 (default: $SLURM_ARRAY_TASK_ID)");
      sub.add_option("--memory", a->memory, "byte budget, e.g. 2GiB (overrides budget.memory)");
      sub.add_option("--threads", a->threads, "worker threads (overrides budget.threads; 0 keeps it)");
      sub.add_flag("-v,--verbose", a->verbose, "debug logging");
      return [a] { return citylod::cli::buildJob(*a); };
    });

citylod::cli::Register regMerge(
    "merge-jobs", "merge the parts of a planned build into one tileset (refuses while a part is missing or differs)",
    [](CLI::App& sub) -> citylod::cli::Action {
      sub.alias("merge");  // the spelling of the design: citylod merge MANIFEST
      auto a = std::make_shared<MergeArgs>();
      sub.add_option("manifest", a->manifest, "manifest.json written by citylod plan")->required()->check(CLI::ExistingFile);
      sub.add_option("-c,--config", a->config, "run config (default: the manifest's; must have the planned hash)");
      sub.add_option("--output", a->output, "output folder (default: the config's output)");
      sub.add_option("--memory", a->memory, "byte budget, e.g. 2GiB (overrides budget.memory)");
      sub.add_option("--threads", a->threads, "worker threads (overrides budget.threads; 0 keeps it)");
      sub.add_flag("-v,--verbose", a->verbose, "debug logging");
      return [a] {
        auto log = citylod::cli::logger(a->verbose);
        return guarded(*log, [&] {
          const auto m = citylod::jobs::readManifest(a->manifest);
          auto cfg = citylod::jobs::loadJobConfig(m, a->config);
          applyOverrides(cfg, a->memory, a->threads);
          if (!a->output.empty()) {
            cfg.output = fs::weakly_canonical(fs::absolute(a->output)).string();
            cfg.store = (fs::path(cfg.output) / ".store").string();
            cfg.report = (fs::path(cfg.output) / "report.json").string();
          }
          const auto s = citylod::jobs::mergeParts(cfg, m, log);
          log->info("{} tiles, {} failed; {} nodes in {} levels", s.tiles, s.failedTiles, s.nodes, s.levels);
          std::cout << "tileset: " << s.tilesetPath << "\nreport:  " << s.reportPath << "\n";
          return s.ok ? 0 : 1;
        });
      };
    });

}  // namespace

int citylod::cli::buildJob(const BuildJobArgs& a) {
  auto log = logger(a.verbose);
  return guarded(*log, [&] {
    int job = a.job;
    if (job < 0) {
      const char* env = std::getenv("SLURM_ARRAY_TASK_ID");
      if (!env) throw citylod::jobs::JobsError("give --job K (or run it as a Slurm array task)");
      job = std::atoi(env);
    }
    const auto m = citylod::jobs::readManifest(a.manifest);
    auto cfg = citylod::jobs::loadJobConfig(m, a.config);
    applyOverrides(cfg, a.memory, a.threads);
    const auto s = citylod::jobs::buildPart(cfg, m, job, log);
    log->info("job {}: {} tiles, {} failed; part store {}", job, s.tiles, s.failedTiles, m.jobs[std::size_t(job)].store);
    return s.ok ? 0 : 1;
  });
}
