#include "engine/config.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "engine/core/record_io.h"
#include "stages/colour/options.h"
#include "stages/export/options.h"
#include "stages/ingest/options.h"
#include "stages/lod/options.h"
#include "stages/merge/options.h"
#include "stages/stitch/options.h"

namespace fs = std::filesystem;

namespace citylod {

bool RunConfig::runs(const std::string& stage) const {
  return std::find(pipeline.begin(), pipeline.end(), stage) != pipeline.end();
}

namespace {

using R = RunConfig;

/// The keys of one section of the config file ("" = the top level), each bound to its field of
/// RunConfig through the stage's own table.
struct Section {
  std::string name;
  std::vector<Option<R>> options;
};

/// A stage table's options, as options of RunConfig (`acc` gives the stage's struct).
template <class S, class Acc>
std::vector<Option<R>> lift(const OptionTable<S>& table, Acc acc) {
  std::vector<Option<R>> out;
  for (const Option<S>& o : table.options()) {
    Option<R> r;
    r.info = o.info;
    r.set = [set = o.set, acc](R& c, const OptionValue& v) { set(acc(c), v); };
    r.get = [get = o.get, acc](const R& c) { return get(acc(const_cast<R&>(c))); };
    out.push_back(std::move(r));
  }
  return out;
}

template <class Acc>
Option<R> pathOption(std::string key, Acc acc, Phase phase, std::string doc) {
  OptionTable<R> t(phase);
  std::string example = "elsewhere/" + key;
  t.scalar<std::string>(std::move(key), acc, nullptr, "", "", example, std::move(doc));
  return t.options().front();
}

std::vector<Option<R>> topLevel() {
  std::vector<Option<R>> top;
  top.push_back(pathOption("input", [](R& c) -> std::string& { return c.input; }, Phase::Ingest,
                         "production folder, `.ply` or `tileset.json` (required; relative to the config file)"));
  // No output byte depends on where the output folder is (the tileset's URIs are relative); a
  // content file missing from the folder is exported again (engine/pipeline.cpp).
  top.push_back(pathOption("output", [](R& c) -> std::string& { return c.output; }, Phase::Run,
                           "output folder (required; relative to the config file)"));
  top.push_back(pathOption("store", [](R& c) -> std::string& { return c.store; }, Phase::Run,
                         "LMDB store folder; default `<output>/.store`"));
  top.push_back(pathOption("report", [](R& c) -> std::string& { return c.report; }, Phase::Run,
                         "run report; default `<output>/report.json`"));
  top.push_back(pathOption("trace", [](R& c) -> std::string& { return c.trace; }, Phase::Run,
                         "Chrome-trace / Perfetto JSON of every work item; default none"));
  OptionTable<R> t(Phase::Run);
  t.custom(
      "on_error", "one of continue, stop", "", "", "stop",
      "`continue`: bad tiles are reported and skipped; `stop`: the first bad tile stops the run",
      [](R& c, const OptionValue& v) {
        const std::string s = options_detail::one(v);
        if (s != "continue" && s != "stop") throw OptionValueError("must be one of continue, stop (got " + s + ")");
        c.stopOnError = s == "stop";
      },
      [](const R& c) { return OptionValue::scalar(c.stopOnError ? "stop" : "continue"); });
  // The phases that run enter every hash as on/off (stageConfigHash); the key itself enters from
  // colour on, the first phase it can switch.
  t.custom(
       "pipeline", "a list of ingest, colour, lod, export", "", "", "[ingest, colour, lod, export]",
       "stages to run, of `ingest, colour, lod, export` (the example configs add `colour`); without `lod`, parents "
       "are empty grouping nodes",
       [](R& c, const OptionValue& v) {
         std::vector<std::string> p;
         for (const auto& s : v.items) {
           if (s != "ingest" && s != "colour" && s != "lod" && s != "export")
             throw OptionValueError("must be one of ingest, colour, lod, export (got " + s + ")");
           p.push_back(s);
         }
         if (p.empty()) throw OptionValueError("must name at least one stage (got [])");
         c.pipeline = p;
       },
       [](const R& c) { return OptionValue{c.pipeline, true}; })
      .enters(Phase::Colour);
  for (const auto& o : t.options()) top.push_back(o);
  return top;
}

std::vector<Option<R>> budgetOptions() {
  OptionTable<R> t(Phase::Run);
  addBytes<std::size_t>(t, "memory", [](R& c) -> std::size_t& { return c.budget.memoryBytes; }, 16u << 20, false,
                        "1GiB", "cap on the summed working-set estimates of the work in flight (`512MiB`, `4GB`, bytes)");
  t.range<unsigned>("threads", [](R& c) -> unsigned& { return c.budget.threads; }, 0, 1024, "", "1",
                    "worker threads, 0 = all cores");
  return t.options();
}

/// Every section in the order the resolved config and the docs list them.
const std::vector<Section>& sections() {
  static const std::vector<Section> all = [] {
    std::vector<Section> s;
    s.push_back({"", topLevel()});
    s.push_back({"budget", budgetOptions()});
    s.push_back({"ingest", lift(ingestOptionTable(), [](R& c) -> IngestOptions& { return c.ingest; })});
    s.push_back({"georef", lift(georefOptionTable(), [](R& c) -> GeorefOptions& { return c.ingest.georef; })});
    s.push_back({"lod", lift(lodOptionTable(), [](R& c) -> LodOptions& { return c.lod; })});
    s.push_back({"stitch", lift(stitch::stitchOptionTable(), [](R& c) -> stitch::StitchOptions& { return c.stitch; })});
    s.push_back({"colour", lift(colour::colourOptionTable(), [](R& c) -> colour::ColourOptions& { return c.colour; })});
    s.push_back({"export", lift(exportOptionTable(), [](R& c) -> ExportOptions& { return c.exportOptions; })});
    s.push_back({"merge", lift(mergeOptionTable(), [](R& c) -> MergeOptions& { return c.merge; })});
    return s;
  }();
  return all;
}

std::string fullKey(const Section& s, const Option<R>& o) { return s.name.empty() ? o.info.key : s.name + "." + o.info.key; }

std::string valueText(const OptionValue& v) {
  if (!v.list) return v.items.empty() ? "" : v.items[0];
  std::string t = "[";
  for (std::size_t i = 0; i < v.items.size(); ++i) t += (i ? ", " : "") + v.items[i];
  return t + "]";
}

struct Ctx {
  std::string where;
  [[noreturn]] void fail(const YAML::Node& n, const std::string& path, const std::string& msg) const {
    std::ostringstream o;
    o << where;
    if (n.IsDefined() && n.Mark().line >= 0) o << ":" << n.Mark().line + 1 << ":" << n.Mark().column + 1;
    o << ": " << path << ": " << msg;
    throw ConfigError(o.str());
  }
};

/// Every mapping in the document: a key given twice is an error (YAML forbids it; the parser
/// would keep the first silently).
void rejectDuplicateKeys(const Ctx& ctx, const YAML::Node& n, const std::string& path) {
  if (n.IsMap()) {
    std::map<std::string, int> seen;
    for (const auto& kv : n) {
      const std::string k = kv.first.IsScalar() ? kv.first.Scalar() : "?";
      const std::string sub = path.empty() ? k : path + "." + k;
      if (auto it = seen.find(k); it != seen.end())
        ctx.fail(kv.first, sub, "key given twice (first on line " + std::to_string(it->second + 1) + ")");
      seen[k] = kv.first.Mark().line;
      rejectDuplicateKeys(ctx, kv.second, sub);
    }
  } else if (n.IsSequence()) {
    for (const auto& e : n) rejectDuplicateKeys(ctx, e, path);
  }
}

OptionValue toValue(const Ctx& ctx, const YAML::Node& n, const std::string& path) {
  if (n.IsScalar()) return OptionValue::scalar(n.Scalar());
  if (n.IsSequence()) {
    OptionValue v;
    v.list = true;
    for (const auto& e : n) {
      if (!e.IsScalar()) ctx.fail(e, path, "expected a list of values, got a nested collection");
      v.items.push_back(e.Scalar());
    }
    return v;
  }
  ctx.fail(n, path, "expected a value, got a mapping");
}

/// Reads one mapping (`node`) into the options of section `s`; unknown keys are errors that
/// list the known ones. `extra` names keys handled by the caller (the section names).
void readSection(const Ctx& ctx, const YAML::Node& node, const Section& s, RunConfig& c,
                 const std::set<std::string>& extra = {}) {
  if (!node.IsDefined() || node.IsNull()) return;
  if (!node.IsMap()) ctx.fail(node, s.name, "expected a mapping");
  std::map<std::string, const Option<R>*> byKey;
  for (const auto& o : s.options) byKey[o.info.key] = &o;
  for (const auto& kv : node) {
    const std::string k = kv.first.as<std::string>();
    const std::string path = s.name.empty() ? k : s.name + "." + k;
    if (extra.count(k)) continue;
    auto it = byKey.find(k);
    if (it == byKey.end()) {
      std::set<std::string> known(extra);
      for (const auto& [name, o] : byKey) known.insert(name);
      std::string list;
      for (const auto& name : known) list += (list.empty() ? "" : ", ") + name;
      ctx.fail(kv.first, path, "unknown key (known here: " + list + ")");
    }
    if (!kv.second.IsDefined() || kv.second.IsNull()) continue;  // `key:` with no value keeps the default
    try {
      it->second->set(c, toValue(ctx, kv.second, path));
    } catch (const OptionValueError& e) {
      ctx.fail(kv.second, path, e.what());
    }
  }
}

std::string resolvePath(const std::string& p, const std::string& baseDir) {
  if (p.empty() || baseDir.empty()) return p;
  fs::path path(p);
  if (path.is_absolute()) return p;
  return (fs::path(baseDir) / path).lexically_normal().string();
}

/// Whether a phase's options matter to a config (the phase runs and is switched on).
bool active(const RunConfig& c, Phase p) {
  switch (p) {
    case Phase::Stitch: return c.stitch.enabled;
    case Phase::Colour: return c.runs("colour") && c.colour.enabled;
    case Phase::Lod: return c.runs("lod");
    case Phase::Merge: return c.merge.enabled;
    default: return true;
  }
}

int algorithmVersion(Phase p) {
  switch (p) {
    case Phase::Ingest: return kIngestAlgorithmVersion;
    case Phase::Stitch: return stitch::kStitchAlgorithmVersion;
    case Phase::Colour: return colour::kColourAlgorithmVersion;
    case Phase::Lod: return kLodAlgorithmVersion;
    default: return 0;
  }
}

Phase phaseOf(const std::string& stage) {
  for (Phase p : {Phase::Ingest, Phase::Stitch, Phase::Colour, Phase::Lod, Phase::Merge, Phase::Export})
    if (stage == phaseName(p)) return p;
  throw std::logic_error("stageConfigHash: no phase '" + stage + "'");
}

}  // namespace

std::size_t parseByteSize(const std::string& text) {
  try {
    return parseBytes(text);
  } catch (const OptionValueError& e) {
    throw ConfigError(e.what());
  }
}

RunConfig parseConfig(const std::string& text, const std::string& where, const std::string& baseDir) {
  Ctx ctx{where};
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    throw ConfigError(where + ":" + std::to_string(e.mark.line + 1) + ":" + std::to_string(e.mark.column + 1) +
                      ": YAML syntax error: " + e.msg);
  }
  rejectDuplicateKeys(ctx, root, "");
  RunConfig c;
  c.sourceFile = where;
  const auto& all = sections();
  std::set<std::string> sectionNames;
  for (const auto& s : all)
    if (!s.name.empty()) sectionNames.insert(s.name);
  readSection(ctx, root, all.front(), c, sectionNames);
  if (root.IsMap())
    for (const auto& s : all)
      if (!s.name.empty()) readSection(ctx, root[s.name], s, c);

  if (c.input.empty()) throw ConfigError(where + ": input: required (the production to process)");
  if (c.output.empty()) throw ConfigError(where + ": output: required (the folder to write the tileset to)");
  c.input = resolvePath(c.input, baseDir);
  c.output = resolvePath(c.output, baseDir);
  c.store = c.store.empty() ? (fs::path(c.output) / ".store").string() : resolvePath(c.store, baseDir);
  c.report = c.report.empty() ? (fs::path(c.output) / "report.json").string() : resolvePath(c.report, baseDir);
  c.trace = resolvePath(c.trace, baseDir);
  // georef.srs naming a WKT file: relative to the config's folder, like the other paths (an EPSG
  // code, a WKT or PROJ string is no file there and stays as written).
  if (auto& srs = c.ingest.georef.srs; !srs.empty() && !fs::path(srs).is_absolute()) {
    std::error_code ec;
    const fs::path p = fs::path(baseDir) / srs;
    if (!baseDir.empty() && fs::is_regular_file(p, ec)) srs = p.lexically_normal().string();
  }
  return c;
}

RunConfig loadConfig(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path + ": cannot open the config file");
  std::stringstream ss;
  ss << in.rdbuf();
  auto base = fs::absolute(fs::path(path)).parent_path().string();
  return parseConfig(ss.str(), path, base);
}

std::string resolvedConfigYaml(const RunConfig& c) {
  YAML::Emitter e;
  e << YAML::BeginMap;
  for (const auto& s : sections()) {
    if (!s.name.empty()) e << YAML::Key << s.name << YAML::Value << YAML::BeginMap;
    for (const auto& o : s.options) {
      const OptionValue v = o.get(c);
      if (!v.list && (v.items.empty() || v.items[0].empty())) continue;  // an unset path (trace)
      e << YAML::Key << o.info.key << YAML::Value;
      if (v.list) e << YAML::Flow << v.items;
      else e << v.items[0];
    }
    if (!s.name.empty()) e << YAML::EndMap;
  }
  e << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

std::string stageConfigHash(const RunConfig& c, const std::string& stage) {
  const Phase upTo = phaseOf(stage);
  std::string text = "citylod-options-v2";
  for (Phase p : {Phase::Ingest, Phase::Stitch, Phase::Colour, Phase::Lod, Phase::Merge, Phase::Export}) {
    if (p > upTo) break;
    text += std::string(";") + phaseName(p);
    if (!active(c, p)) {
      text += "=off";
      continue;
    }
    text += "=v" + std::to_string(algorithmVersion(p)) + "{";
    for (const auto& s : sections())
      for (const auto& o : s.options)
        if (o.info.phase == p) text += fullKey(s, o) + "=" + valueText(o.get(c)) + ";";
    text += "}";
  }
  return record::fnvHex(text);
}

std::vector<ConfigKey> configKeys() {
  const RunConfig defaults;
  std::vector<ConfigKey> keys;
  for (const auto& s : sections())
    for (const auto& o : s.options) keys.push_back({fullKey(s, o), o.info, valueText(o.get(defaults))});
  return keys;
}

std::string configKeysMarkdown() {
  auto cell = [](std::string t) {
    std::string out;
    for (char ch : t) out += ch == '|' ? std::string("\\|") : std::string(1, ch);
    return out;
  };
  std::ostringstream o;
  o << "| key | default | values | meaning | enters |\n|---|---|---|---|---|\n";
  for (const auto& k : configKeys()) {
    std::string def = k.defaultValue.empty() ? (k.key == "input" || k.key == "output" ? "required" : "none")
                                             : "`" + k.defaultValue + "`";
    if (k.key == "store") def = "`<output>/.store`";
    if (k.key == "report") def = "`<output>/report.json`";
    std::string values = k.info.type;
    if (!k.info.range.empty()) values += ", " + k.info.range;
    if (!k.info.unit.empty()) values += " (" + k.info.unit + ")";
    o << "| `" << k.key << "` | " << cell(def) << " | " << cell(values) << " | " << cell(k.info.doc) << " | "
      << (k.info.phase == Phase::Run ? "none" : phaseName(k.info.phase)) << " |\n";
  }
  return o.str();
}

}  // namespace citylod
