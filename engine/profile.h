// Per-stage profile of a run and an optional Chrome-trace (Perfetto) recorder.
//
// Every work item is measured by a Profiler::Scope (wall, thread CPU, bytes in/out, input
// triangles). While a stage has items in flight, every RSS sample (taken when an item starts
// or ends, and on each sampleRss() call, e.g. from the executor's tick) raises that stage's
// peakRssBytes: the largest resident set seen while the stage was working. With tracing on,
// each item becomes a complete ("X") event on its worker's track, and each sampleRss() adds
// counter ("C") events for RSS and in-flight bytes: the JSON opens in Perfetto / chrome://tracing.
#pragma once

#include <chrono>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

namespace citylod {

struct StageProfile {
  std::string name;
  std::uint64_t items = 0;    ///< jobs that did work
  std::uint64_t skipped = 0;  ///< jobs skipped because a completion record existed (resume)
  std::uint64_t failed = 0;   ///< jobs whose input was bad
  std::uint64_t bytesIn = 0;
  std::uint64_t bytesOut = 0;
  std::uint64_t triangles = 0;  ///< triangles the stage's items consumed (Scope::setTriangles); 0 = not given
  double wallSeconds = 0;     ///< sum over jobs of their wall time
  double cpuSeconds = 0;      ///< sum over jobs of their thread CPU time
  double waitSeconds = 0;     ///< time ready jobs waited to be admitted
  std::uint64_t peakRssBytes = 0;  ///< largest process RSS sampled while this stage had jobs in flight
  /// Largest anonymous RSS (heap, stacks: RSS less file-backed pages such as the LMDB map,
  /// which the kernel reclaims under pressure) sampled while this stage had jobs in flight.
  std::uint64_t peakAnonRssBytes = 0;
  std::uint32_t maxConcurrent = 0;  ///< most of this stage's jobs in flight at once
  double firstStartSeconds = -1;    ///< first job start, seconds since the profiler started; -1 = none
  double lastEndSeconds = -1;       ///< last job end, seconds since the profiler started; -1 = none
};

/// Thread-safe collector of stage profiles and trace events.
class Profiler {
 public:
  explicit Profiler(std::vector<std::string> stageNames, bool trace);

  /// Measures one job; call finish() when it ends (the destructor finishes an unfinished
  /// scope as a job without bytes).
  class Scope {
   public:
    Scope(Profiler& p, std::size_t stage, std::string label);
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;
    /// Triangles this job consumed (input triangles for ingest, children's for lod); shows as
    /// the stage's triangles and its triangles/s. Call before finish().
    void setTriangles(std::uint64_t triangles) { triangles_ = triangles; }
    void finish(std::uint64_t bytesIn, std::uint64_t bytesOut, bool failed, bool skipped);
    ~Scope();
   private:
    Profiler& p_;
    std::size_t stage_;
    std::string label_;
    std::chrono::steady_clock::time_point t0_;
    double cpu0_;
    std::uint64_t triangles_ = 0;
    bool finished_ = false;
  };

  std::vector<StageProfile> stages() const;
  void setWait(std::size_t stage, double seconds);

  /// Records a sample of the process RSS (bytes) and, when known, the executor's in-flight
  /// estimate: raises peakRssBytes (and peakAnonRssBytes) of every stage with jobs in flight;
  /// a counter event when tracing. rss = 0 reads both now (/proc/self/statm: resident, and
  /// resident less shared = anonymous); a given rss counts as anonymous too.
  void sampleRss(std::size_t rssBytes = 0, std::size_t inFlightBytes = 0);

  /// Seconds since the profiler was created (the run's clock for traces and stage spans).
  double elapsedSeconds() const;

  /// The stages as the run report's "stages" array: name, items, skipped, failed, bytes_in,
  /// bytes_out, triangles, wall_seconds, cpu_seconds, wait_seconds, peak_rss_bytes,
  /// peak_anon_rss_bytes, max_concurrent, first_start_seconds, last_end_seconds.
  nlohmann::json stagesJson() const;

  /// Chrome trace event format (JSON object with traceEvents), or null when not tracing.
  /// Work items are "X" events (ts/dur in microseconds, pid 1, tid = worker 1..n, args with
  /// bytes); "M" events name the process and the worker threads; "C" events carry RSS and
  /// in-flight MiB.
  nlohmann::json traceJson() const;

 private:
  struct Event {
    std::string name, cat;
    double tsMicros, durMicros;
    std::uint32_t tid;
    std::uint64_t bytesIn, bytesOut;
    bool failed;
  };
  struct Counter {
    double tsMicros;
    double rssMiB, anonMiB, inFlightMiB;
  };
  void noteRssLocked(std::size_t rss, std::size_t anon);
  std::uint32_t threadIndexLocked(std::thread::id id);

  mutable std::mutex mu_;
  std::vector<StageProfile> stages_;
  std::vector<std::uint32_t> inFlight_;
  bool trace_;
  std::vector<Event> events_;
  std::vector<Counter> counters_;
  std::map<std::thread::id, std::uint32_t> threads_;
  std::chrono::steady_clock::time_point start_;
};

double threadCpuSeconds();

/// Resident set of this process now (/proc/self/statm): all resident bytes, and the anonymous
/// part (resident less shared, i.e. less file-backed and shared-memory pages).
struct RssNow {
  std::size_t resident = 0, anonymous = 0;
};
RssNow readRss();

}  // namespace citylod
