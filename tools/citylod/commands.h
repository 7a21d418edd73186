// Subcommands that live in their own file (tools/citylod/cmd_*.cpp): each registers itself with
// a static `Register`, so adding a command touches no shared file. The tool's library is linked
// into the CLI by appending it to the global CMake property CITYLOD_CLI_LIBS in its CMakeLists:
//   set_property(GLOBAL APPEND PROPERTY CITYLOD_CLI_LIBS citylod_compare)
#pragma once

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace citylod::cli {

/// What runs when the subcommand is chosen; returns the exit code.
using Action = std::function<int()>;
/// Adds the subcommand's options to `sub` and returns its action (which reads them).
using Setup = std::function<Action(CLI::App& sub)>;

struct Command {
  std::string name, help;
  Setup setup;
};

inline std::vector<Command>& registeredCommands() {
  static std::vector<Command> commands;
  return commands;
}

struct Register {
  Register(std::string name, std::string help, Setup setup) {
    registeredCommands().push_back({std::move(name), std::move(help), std::move(setup)});
  }
};

/// One part of a planned build (tools/citylod/cmd_jobs.cpp): what `citylod build-job` and
/// `citylod build --manifest M --job K` run. `job` < 0: $SLURM_ARRAY_TASK_ID. Returns the exit code.
struct BuildJobArgs {
  std::string config, manifest, memory;
  int job = -1;
  unsigned threads = 0;
  bool verbose = false;
};
int buildJob(const BuildJobArgs& args);

/// The CLI's logger ("citylod", stderr, coloured), created on first use: info, or debug when verbose.
inline std::shared_ptr<spdlog::logger> logger(bool verbose) {
  auto log = spdlog::get("citylod");
  if (!log) log = spdlog::stderr_color_mt("citylod");
  log->set_pattern("%^[%H:%M:%S %l]%$ %v");
  log->set_level(verbose ? spdlog::level::debug : spdlog::level::info);
  return log;
}

}  // namespace citylod::cli
