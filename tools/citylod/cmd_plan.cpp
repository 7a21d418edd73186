// `citylod plan CONFIG --jobs N --out DIR`: a city as subtree jobs (engine/jobs.h): cuts the
// quadtree, balances the subtrees over N jobs by input bytes, writes DIR/manifest.json and the
// Slurm scripts (citylod.sbatch array, merge.sbatch, submit.sh).
#include <spdlog/spdlog.h>

#include <iostream>
#include <memory>

#include "engine/jobs.h"
#include "tools/citylod/commands.h"

namespace {

struct PlanArgs {
  std::string config;
  citylod::jobs::PlanOptions options;
  bool verbose = false;
};

citylod::cli::Register regPlan(
    "plan", "split a build into N subtree jobs: job manifest and a Slurm array script (then build-job, merge-jobs)",
    [](CLI::App& sub) -> citylod::cli::Action {
      auto a = std::make_shared<PlanArgs>();
      auto& o = a->options;
      sub.add_option("config", a->config, "run config (YAML); with 'colour' in its pipeline the plan samples every border and solves the tile graph once (colour.plan)")
          ->required()
          ->check(CLI::ExistingFile);
      sub.add_option("--jobs", o.jobs, "number of jobs (Slurm array tasks)")->required()->check(CLI::PositiveNumber);
      sub.add_option("--out", o.outDir, "plan folder: manifest.json, scripts, logs/, parts/<job>/")->required();
      sub.add_option("--cut-level", o.cutLevel, "quadtree level of the subtree roots (default: chosen for balance)");
      sub.add_option("--cpus-per-task", o.slurm.cpusPerTask, "Slurm CPUs per job (default: budget.threads, or 4)");
      sub.add_option("--mem", o.slurm.mem, "Slurm memory per job, e.g. 4G (default: budget.memory + 1GiB)");
      sub.add_option("--time", o.slurm.time, "Slurm time limit per job, e.g. 04:00:00 (default: the partition's)");
      sub.add_option("--partition", o.slurm.partition, "Slurm partition");
      sub.add_option("--account", o.slurm.account, "Slurm account");
      sub.add_option("--max-parallel", o.slurm.maxParallel, "at most this many jobs at once (--array=0-N%M)");
      sub.add_option("--citylod", o.slurm.citylod, "citylod executable the jobs run (default: this one)");
      sub.add_flag("-v,--verbose", a->verbose, "debug logging");
      return [a] {
        auto log = citylod::cli::logger(a->verbose);
        try {
          const auto m = citylod::jobs::planJobs(a->config, a->options, *log);
          const std::string dir = m.dir;
          std::cout << "manifest: " << dir << "/manifest.json\n"
                    << "slurm:    sbatch " << dir << "/citylod.sbatch   (or " << dir << "/submit.sh: parts, then the merge)\n"
                    << "by hand:  citylod build-job --manifest " << dir << "/manifest.json --job K   (K = 0.."
                    << m.jobs.size() - 1 << ")\n"
                    << "merge:    citylod merge-jobs " << dir << "/manifest.json\n";
          return 0;
        } catch (const citylod::ConfigError& e) {
          log->error("{}", e.what());
          return 2;
        } catch (const citylod::jobs::JobsError& e) {
          log->error("{}", e.what());
          return 2;
        } catch (const std::exception& e) {
          log->error("{}", e.what());
          return 3;
        }
      };
    });

}  // namespace
