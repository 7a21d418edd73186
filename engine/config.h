// A run, described by one YAML config file. Unknown keys are errors that say where they are;
// the resolved config (defaults filled in) is written next to the output.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/core/options.h"
#include "stages/colour/colour.h"
#include "stages/export/export.h"
#include "stages/ingest/ingest.h"
#include "stages/lod/lod.h"
#include "stages/merge/merge.h"
#include "stages/stitch/stitch.h"

namespace citylod {

/// A config that cannot be used. what() = "<file>:<line>:<col>: <key path>: <problem>".
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct BudgetOptions {
  std::size_t memoryBytes = std::size_t(2) << 30;  ///< `budget.memory`: in-flight working set cap (e.g. "2GiB")
  unsigned threads = 0;                             ///< `budget.threads`: worker threads, 0 = all cores
};

struct RunConfig {
  std::string sourceFile;   ///< the config file this came from ("" = built from the command line)
  std::string input;        ///< `input`: production folder, .ply or tileset.json (relative to the config file)
  std::string output;       ///< `output`: output folder (relative to the config file)
  std::string store;        ///< `store`: LMDB store folder; default <output>/.store
  std::string report;       ///< `report`: run report JSON; default <output>/report.json
  std::string trace;        ///< `trace`: Chrome-trace JSON of every work item; default none
  bool stopOnError = false; ///< `on_error`: "continue" (default: failed tiles are reported) or "stop"
  /// `pipeline`: the stages to run, in order. Known: ingest, colour, lod, export.
  std::vector<std::string> pipeline{"ingest", "lod", "export"};
  BudgetOptions budget;
  IngestOptions ingest;
  LodOptions lod;
  ExportOptions exportOptions;
  colour::ColourOptions colour;  ///< `colour`: cross-tile colour balancing of the leaves (stages/colour/README.md)
  MergeOptions merge;  ///< `merge`: the depth-first merge pass between lod and export
  stitch::StitchOptions stitch;  ///< `stitch`: border stitching of the leaves after ingest (stages/stitch/README.md)

  bool runs(const std::string& stage) const;
};

/// Parses a config file. Relative paths are resolved against the file's folder.
RunConfig loadConfig(const std::string& path);
/// Parses config text (`where` names it in errors); relative paths resolve against `baseDir`.
RunConfig parseConfig(const std::string& text, const std::string& where, const std::string& baseDir);
/// The resolved config as YAML (every option, defaults filled in).
std::string resolvedConfigYaml(const RunConfig& config);
/// Hash of what a phase's output depends on, hex: the options of that phase and of every phase
/// before it that runs (each key's OptionInfo::phase), the phases' on/off and algorithm versions.
/// `stage`: ingest, stitch, colour, lod, merge or export.
std::string stageConfigHash(const RunConfig& config, const std::string& stage);

/// One config key as the tables describe it (engine/core/options.h), with its default's text.
struct ConfigKey {
  std::string key;  ///< "lod.jpeg_quality"
  OptionInfo info;
  std::string defaultValue;
};
/// Every key, in the order of the resolved config.
std::vector<ConfigKey> configKeys();
/// The README's config table (`citylod options`), made from configKeys().
std::string configKeysMarkdown();

/// Parses "2GiB", "512MiB", "1.5G", "1000000" into bytes. Throws ConfigError.
std::size_t parseByteSize(const std::string& text);

}  // namespace citylod
