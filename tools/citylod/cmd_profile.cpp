// `citylod profile REPORT [--trace FILE] [--threads N] [--json FILE]`: per-stage time, throughput,
// parallel efficiency and memory of a build, from its report.json; checks a --trace file.
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "tools/citylod/commands.h"
#include "tools/profile/profile.h"

namespace {

struct ProfileArgs {
  std::string report, trace, json;
  citylod::profile::ProfileOptions options;
};

citylod::cli::Register regProfile(
    "profile", "per-stage summary of a build's report.json (slowest stage, throughput, parallel efficiency, RSS); checks a --trace file",
    [](CLI::App& sub) -> citylod::cli::Action {
      auto a = std::make_shared<ProfileArgs>();
      sub.add_option("report", a->report, "report.json of a build (or its output folder)")->required();
      sub.add_option("--trace", a->trace, "the build's --trace file: check it is valid Chrome-trace JSON and matches the report");
      sub.add_option("--threads", a->options.threads, "worker threads of the run (default: from the report)");
      sub.add_option("--json", a->json, "write the summary as JSON here");
      return [a] {
        std::string path = a->report;
        if (std::filesystem::is_directory(path)) path = (std::filesystem::path(path) / "report.json").string();
        const auto r = citylod::profile::profileFiles(path, a->trace, a->options);
        std::cout << r.text;
        if (!a->json.empty() && !r.json.is_null()) std::ofstream(a->json) << r.json.dump(2) << "\n";
        return r.exitCode;
      };
    });

}  // namespace
