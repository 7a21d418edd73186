// Summary of a build's run report and check of its Chrome trace (see profile.h).
#include "tools/profile/profile.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <thread>

namespace citylod::profile {

using nlohmann::json;

namespace {

double num(const json& j, const char* key, double dflt = 0) {
  auto it = j.find(key);
  return it != j.end() && it->is_number() ? it->get<double>() : dflt;
}

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

std::string si(double v) {
  const char* suffix[] = {"", "k", "M", "G", "T"};
  int k = 0;
  while (std::abs(v) >= 999.5 && k < 4) {
    v /= 1000;
    ++k;
  }
  return fmt(k == 0 ? "%.0f" : std::abs(v) < 9.995 ? "%.2f" : std::abs(v) < 99.95 ? "%.1f" : "%.0f", v) + suffix[k];
}

std::string mib(double bytes) { return fmt("%.1f", bytes / 1048576.0); }

/// Worker threads of the run and where the number came from.
std::pair<unsigned, std::string> runThreads(const json& report, const ProfileOptions& o) {
  if (o.threads) return {o.threads, "--threads"};
  if (report.contains("threads") && report["threads"].is_number_unsigned() && report["threads"].get<unsigned>() > 0)
    return {report["threads"].get<unsigned>(), "report"};
  if (report.contains("config") && report["config"].is_string()) {
    try {
      const YAML::Node cfg = YAML::Load(report["config"].get<std::string>());
      if (cfg["budget"] && cfg["budget"]["threads"]) {
        const unsigned t = cfg["budget"]["threads"].as<unsigned>();
        if (t > 0) return {t, "budget.threads"};
      }
    } catch (const YAML::Exception&) {
    }
  }
  const unsigned hc = std::max(1u, std::thread::hardware_concurrency());
  return {hc, "budget.threads 0 = all cores; this machine's"};
}

/// Text table with right-aligned columns (first column left-aligned).
std::string table(const std::vector<std::vector<std::string>>& rows) {
  std::vector<std::size_t> w;
  for (const auto& r : rows)
    for (std::size_t i = 0; i < r.size(); ++i) {
      if (w.size() <= i) w.push_back(0);
      w[i] = std::max(w[i], r[i].size());
    }
  std::string out;
  for (std::size_t ri = 0; ri < rows.size(); ++ri) {
    const auto& r = rows[ri];
    for (std::size_t i = 0; i < r.size(); ++i) {
      const std::string pad(w[i] - r[i].size(), ' ');
      out += i == 0 ? r[i] + pad : "  " + pad + r[i];
    }
    out += "\n";
    if (ri == 0) {
      std::size_t total = 0;
      for (auto x : w) total += x + 2;
      out += std::string(total - 2, '-') + "\n";
    }
  }
  return out;
}

}  // namespace

TraceCheck checkTrace(const json& trace) {
  TraceCheck c;
  auto err = [&](const std::string& e) {
    if (c.errors.size() < 20) c.errors.push_back(e);
  };
  const json* events = nullptr;
  if (trace.is_array()) events = &trace;
  else if (trace.is_object() && trace.contains("traceEvents") && trace["traceEvents"].is_array()) events = &trace["traceEvents"];
  if (!events) {
    err("not Chrome trace JSON: expected an object with a \"traceEvents\" array, or an array of events");
    return c;
  }
  std::map<std::pair<std::int64_t, std::int64_t>, std::vector<std::pair<double, double>>> perThread;
  std::map<std::string, std::size_t> perCat;
  double t0 = 1e300, t1 = -1e300;
  for (std::size_t i = 0; i < events->size(); ++i) {
    const json& e = (*events)[i];
    ++c.events;
    const std::string at = "event " + std::to_string(i);
    if (!e.is_object()) {
      err(at + ": not an object");
      continue;
    }
    if (!e.contains("ph") || !e["ph"].is_string() || e["ph"].get<std::string>().size() != 1) {
      err(at + ": \"ph\" missing or not a one-letter string");
      continue;
    }
    const std::string ph = e["ph"];
    const bool hasPidTid = e.contains("pid") && e["pid"].is_number_integer() && e.contains("tid") && e["tid"].is_number_integer();
    if (ph == "X") {
      if (!e.contains("name") || !e["name"].is_string()) err(at + ": X event without a string \"name\"");
      if (!e.contains("ts") || !e["ts"].is_number()) { err(at + ": X event without a numeric \"ts\""); continue; }
      if (!e.contains("dur") || !e["dur"].is_number() || e["dur"].get<double>() < 0) {
        err(at + ": X event without \"dur\" >= 0");
        continue;
      }
      if (!hasPidTid) { err(at + ": X event without integer \"pid\" and \"tid\""); continue; }
      const double ts = e["ts"].get<double>() * 1e-6, dur = e["dur"].get<double>() * 1e-6;
      ++c.workItems;
      ++perCat[e.value("cat", std::string())];
      perThread[{e["pid"].get<std::int64_t>(), e["tid"].get<std::int64_t>()}].push_back({ts, ts + dur});
      t0 = std::min(t0, ts);
      t1 = std::max(t1, ts + dur);
    } else if (ph == "M") {
      if (!e.contains("name") || !e["name"].is_string()) err(at + ": M event without a string \"name\"");
      if (!e.contains("args") || !e["args"].is_object()) err(at + ": M event without \"args\"");
      if (!hasPidTid) err(at + ": M event without integer \"pid\" and \"tid\"");
    } else if (ph == "C") {
      if (!e.contains("name") || !e["name"].is_string()) err(at + ": C event without a string \"name\"");
      if (!e.contains("ts") || !e["ts"].is_number()) err(at + ": C event without a numeric \"ts\"");
      if (!e.contains("args") || !e["args"].is_object()) err(at + ": C event without \"args\"");
      else
        for (const auto& [k, v] : e["args"].items())
          if (!v.is_number()) err(at + ": C event arg \"" + k + "\" is not a number");
    } else if (ph == "B" || ph == "E" || ph == "i" || ph == "I") {
      if (!e.contains("ts") || !e["ts"].is_number()) err(at + ": " + ph + " event without a numeric \"ts\"");
    }
  }
  c.threads = perThread.size();
  for (auto& [tid, iv] : perThread) {
    std::sort(iv.begin(), iv.end());
    double end = -1e300;
    for (const auto& [a, b] : iv) {  // union: nested items (a worker helping while it waits) count once
      if (a >= end) c.busySeconds += b - a, end = b;
      else if (b > end) c.busySeconds += b - end, end = b;
    }
  }
  if (c.workItems) c.spanSeconds = t1 - t0;
  c.itemsPerCategory.assign(perCat.begin(), perCat.end());
  c.valid = c.errors.empty();
  return c;
}

ProfileResult summarize(const json& report, const json* trace, const ProfileOptions& o) {
  ProfileResult r;
  if (!report.is_object() || !report.contains("stages") || !report["stages"].is_array()) {
    r.exitCode = 2;
    r.text = "not a citylod run report: no \"stages\" array\n";
    return r;
  }
  const auto [threads, threadsFrom] = runThreads(report, o);
  const double wall = num(report, "wall_seconds");

  // Triangles by level, for stages whose report does not carry them.
  std::uint64_t allTri = 0, leafTri = 0, belowRootTri = 0;
  int minLevel = 1 << 30, maxLevel = -1;
  if (report.contains("levels") && report["levels"].is_array()) {
    for (const auto& l : report["levels"]) {
      minLevel = std::min(minLevel, l.value("level", 0));
      maxLevel = std::max(maxLevel, l.value("level", 0));
    }
    for (const auto& l : report["levels"]) {
      const auto t = l.value("triangles", std::uint64_t(0));
      allTri += t;
      if (l.value("level", 0) == maxLevel) leafTri = t;
      if (l.value("level", 0) != minLevel) belowRootTri += t;
    }
  }

  std::vector<std::vector<std::string>> rows = {{"stage", "items", "skip", "fail", "in MiB", "out MiB", "wall s", "cpu s",
                                                 "wait s", "span s", "items/s", "MiB/s in", "tri/s", "cpu/wall",
                                                 "busy", "peak RSS MiB", "anon MiB"}};
  json js = json::array();
  double cpuAll = 0, wallAll = 0, peakAnon = -1;
  std::string slowest;
  double slowestWall = -1;
  for (const auto& s : report["stages"]) {
    const std::string name = s.value("name", std::string("?"));
    const double items = num(s, "items"), sw = num(s, "wall_seconds"), cpu = num(s, "cpu_seconds");
    const double first = num(s, "first_start_seconds", -1), last = num(s, "last_end_seconds", -1);
    const double span = first >= 0 && last >= first ? last - first : wall;
    double tri = num(s, "triangles");
    std::string triFrom = "report";
    if (tri <= 0) {
      triFrom = "levels";
      if (name == "ingest") tri = double(leafTri);
      else if (name == "lod") tri = items > 0 ? double(belowRootTri) : 0;
      else if (name == "export") tri = items > 0 ? double(allTri) : 0;
      else triFrom = "none";
    }
    cpuAll += cpu;
    wallAll += sw;
    if (sw > slowestWall) slowestWall = sw, slowest = name;
    const double itemsPerS = span > 0 ? items / span : 0;
    const double mibPerS = span > 0 ? num(s, "bytes_in") / 1048576.0 / span : 0;
    const double triPerS = span > 0 ? tri / span : 0;
    const double cpuPerWall = sw > 0 ? cpu / sw : 0;
    const double busy = wall > 0 ? sw / (wall * threads) : 0;
    const bool hasRss = s.contains("peak_rss_bytes");
    const bool hasAnon = s.contains("peak_anon_rss_bytes");
    if (hasAnon) peakAnon = std::max(peakAnon, num(s, "peak_anon_rss_bytes"));
    rows.push_back({name, fmt("%.0f", items), fmt("%.0f", num(s, "skipped")), fmt("%.0f", num(s, "failed")),
                    mib(num(s, "bytes_in")), mib(num(s, "bytes_out")), fmt("%.1f", sw), fmt("%.1f", cpu),
                    fmt("%.1f", num(s, "wait_seconds")), fmt("%.1f", span), fmt("%.2f", itemsPerS), fmt("%.1f", mibPerS),
                    si(triPerS), fmt("%.2f", cpuPerWall), fmt("%.0f%%", busy * 100),
                    hasRss ? mib(num(s, "peak_rss_bytes")) : std::string("-"),
                    hasAnon ? mib(num(s, "peak_anon_rss_bytes")) : std::string("-")});
    js.push_back({{"name", name}, {"items", items}, {"wall_seconds", sw}, {"cpu_seconds", cpu},
                  {"wait_seconds", num(s, "wait_seconds")}, {"span_seconds", span}, {"items_per_second", itemsPerS},
                  {"mib_in_per_second", mibPerS}, {"triangles", tri}, {"triangles_from", triFrom},
                  {"triangles_per_second", triPerS}, {"cpu_per_wall", cpuPerWall}, {"busy_share", busy},
                  {"peak_rss_bytes", hasRss ? json(num(s, "peak_rss_bytes")) : json(nullptr)},
                  {"peak_anon_rss_bytes", hasAnon ? json(num(s, "peak_anon_rss_bytes")) : json(nullptr)}});
  }
  const double eff = wall > 0 ? cpuAll / (wall * threads) : 0;
  const double util = wall > 0 ? wallAll / (wall * threads) : 0;
  const double budget = num(report, "budget_bytes"), rss = num(report, "peak_rss_bytes");
  const double inflight = num(report, "peak_in_flight_bytes");

  std::string t = table(rows);
  t += "\nrun: " + fmt("%.1f", wall) + " s wall, " + fmt("%.1f", cpuAll) + " s cpu in stage jobs, " + std::to_string(threads) +
       " threads (" + threadsFrom + ")\n";
  t += "parallel efficiency (cpu / (wall x threads)): " + fmt("%.2f", eff) + "; worker busy share (job wall / (wall x threads)): " +
       fmt("%.2f", util) + "\n";
  if (wall > 0 && leafTri > 0)
    t += "input triangles/s end to end: " + si(double(leafTri) / wall) + " (" + si(double(leafTri)) + " input triangles)\n";
  t += "slowest stage (most job wall time): " + slowest + " (" + fmt("%.1f", slowestWall) + " s, " +
       fmt("%.0f%%", wallAll > 0 ? 100 * slowestWall / wallAll : 0) + " of all job time)\n";
  t += "peak RSS " + mib(rss) + " MiB, budget " + mib(budget) + " MiB, peak in flight " + mib(inflight) + " MiB: RSS " +
       (rss <= budget ? "within the budget (" + mib(budget - rss) + " MiB spare)" : mib(rss - budget) + " MiB over the budget") + "\n";
  if (peakAnon >= 0)
    t += "peak anonymous RSS (heap; RSS less file-backed pages such as the LMDB map) while stages ran: " + mib(peakAnon) +
         " MiB\n";
  if (report.contains("store_bytes")) t += "store " + mib(num(report, "store_bytes")) + " MiB\n";

  r.json = {{"stages", js}, {"wall_seconds", wall}, {"cpu_seconds", cpuAll}, {"threads", threads},
            {"threads_from", threadsFrom}, {"parallel_efficiency", eff}, {"worker_busy_share", util},
            {"input_triangles", leafTri}, {"input_triangles_per_second", wall > 0 ? double(leafTri) / wall : 0},
            {"slowest_stage", slowest}, {"peak_rss_bytes", rss}, {"budget_bytes", budget},
            {"peak_in_flight_bytes", inflight}, {"rss_over_budget_bytes", rss - budget},
            {"peak_anon_rss_bytes", peakAnon >= 0 ? json(peakAnon) : json(nullptr)}};

  if (trace) {
    const TraceCheck c = checkTrace(*trace);
    json cats = json::object();
    for (const auto& [cat, n] : c.itemsPerCategory) cats[cat] = n;
    r.json["trace"] = {{"valid", c.valid}, {"errors", c.errors}, {"events", c.events}, {"work_items", c.workItems},
                       {"threads", c.threads}, {"span_seconds", c.spanSeconds}, {"busy_seconds", c.busySeconds},
                       {"items_per_category", cats}};
    t += "\ntrace: " + std::string(c.valid ? "valid" : "INVALID") + " Chrome trace JSON, " + std::to_string(c.events) +
         " events, " + std::to_string(c.workItems) + " work items on " + std::to_string(c.threads) + " threads, span " +
         fmt("%.1f", c.spanSeconds) + " s, threads busy " +
         fmt("%.0f%%", c.spanSeconds > 0 && c.threads ? 100 * c.busySeconds / (c.spanSeconds * double(c.threads)) : 0) + "\n";
    for (const auto& e : c.errors) t += "  error: " + e + "\n";
    if (!c.valid) r.exitCode = 1;
    // Every stage item the report counts is one X event of its category.
    for (const auto& s : report["stages"]) {
      const std::string name = s.value("name", std::string());
      std::size_t inTrace = 0;
      for (const auto& [cat, n] : c.itemsPerCategory)
        if (cat == name) inTrace = n;
      const auto items = s.value("items", std::uint64_t(0));
      if (inTrace != items) {
        t += "  mismatch: stage " + name + " has " + std::to_string(items) + " items in the report, " + std::to_string(inTrace) +
             " in the trace\n";
        r.json["trace"]["errors"].push_back("stage " + name + ": report " + std::to_string(items) + " items, trace " +
                                            std::to_string(inTrace));
        r.exitCode = 1;
      }
    }
  }
  r.text = t;
  return r;
}

ProfileResult profileFiles(const std::string& reportPath, const std::string& tracePath, const ProfileOptions& o) {
  ProfileResult r;
  auto load = [&](const std::string& path, json& out) {
    std::ifstream in(path);
    if (!in) {
      r.exitCode = 2;
      r.text += path + ": cannot read\n";
      return false;
    }
    try {
      out = json::parse(in);
    } catch (const json::exception& e) {
      r.exitCode = tracePath == path ? 1 : 2;
      r.text += path + ": not valid JSON: " + e.what() + "\n";
      return false;
    }
    return true;
  };
  json report, trace;
  if (!load(reportPath, report)) return r;
  if (!tracePath.empty() && !load(tracePath, trace)) return r;
  return summarize(report, tracePath.empty() ? nullptr : &trace, o);
}

}  // namespace citylod::profile
