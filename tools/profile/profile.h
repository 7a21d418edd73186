// `citylod profile REPORT [--trace FILE]`: what a build spent its time and memory on.
//
// From the run report (report.json) a table per stage: items, bytes in/out, summed job wall
// and CPU seconds, time waiting for budget, the stage's active span, throughput (items/s,
// MiB/s, triangles/s), CPU per wall second of its jobs, its share of the workers' time and
// its peak RSS; then the run: wall, CPU, parallel efficiency = CPU / (wall x threads), input
// triangles per second end to end, the slowest stage, peak RSS against the budget.
//
// Triangles per stage come from the report's stage "triangles" when the pipeline recorded
// them, else from its levels: ingest consumes the finest level, lod every level below the
// root(s), export all levels.
//
// With a trace (--trace FILE, the build's Chrome-trace JSON) it checks that the file is valid
// Chrome trace event format (an object with a traceEvents array, or a bare array; every event
// with a string ph; X events with name, numeric ts, dur >= 0, pid, tid; M and C events well
// formed), counts the work items per category against the report's items, and measures from
// it the busy share of each worker thread.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace citylod::profile {

struct ProfileOptions {
  unsigned threads = 0;  ///< worker threads of the run; 0 = from the report (its "threads", else budget.threads, else this machine's cores)
};

struct TraceCheck {
  bool valid = false;                ///< the file is Chrome trace event JSON
  std::vector<std::string> errors;   ///< what is wrong (first 20)
  std::size_t events = 0;            ///< all events
  std::size_t workItems = 0;         ///< "X" events
  std::size_t threads = 0;           ///< distinct (pid, tid) with X events
  double spanSeconds = 0;            ///< first X start to last X end
  double busySeconds = 0;            ///< union of X intervals per thread, summed over threads
  std::vector<std::pair<std::string, std::size_t>> itemsPerCategory;  ///< X events per cat, sorted by name
};

struct ProfileResult {
  int exitCode = 0;     ///< 0 fine; 1 the trace is invalid or disagrees with the report; 2 unreadable input
  std::string text;     ///< the table
  nlohmann::json json;  ///< the same numbers
};

/// Validates a parsed Chrome trace.
TraceCheck checkTrace(const nlohmann::json& trace);

/// The summary of a parsed report (and trace check, when `trace` is not null).
ProfileResult summarize(const nlohmann::json& report, const nlohmann::json* trace, const ProfileOptions& options);

/// Reads report.json (and the trace file when `tracePath` is not empty) and summarizes.
ProfileResult profileFiles(const std::string& reportPath, const std::string& tracePath, const ProfileOptions& options);

}  // namespace citylod::profile
