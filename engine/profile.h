// Per-stage profile of a run and an optional Chrome-trace (Perfetto) recorder.
#pragma once

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>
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
  double wallSeconds = 0;     ///< sum over jobs of their wall time
  double cpuSeconds = 0;      ///< sum over jobs of their thread CPU time
  double waitSeconds = 0;     ///< time ready jobs waited to be admitted
};

/// Thread-safe collector of stage profiles and trace events.
class Profiler {
 public:
  explicit Profiler(std::vector<std::string> stageNames, bool trace);

  /// Measures one job; call finish() when it ends.
  class Scope {
   public:
    Scope(Profiler& p, std::size_t stage, std::string label);
    void finish(std::uint64_t bytesIn, std::uint64_t bytesOut, bool failed, bool skipped);
    ~Scope();
   private:
    Profiler& p_;
    std::size_t stage_;
    std::string label_;
    std::chrono::steady_clock::time_point t0_;
    double cpu0_;
    bool finished_ = false;
  };

  std::vector<StageProfile> stages() const;
  void setWait(std::size_t stage, double seconds);
  /// Chrome trace event format (JSON object with traceEvents), or null when not tracing.
  nlohmann::json traceJson() const;

 private:
  struct Event {
    std::string name, cat;
    double tsMicros, durMicros;
    std::uint64_t tid;
  };
  mutable std::mutex mu_;
  std::vector<StageProfile> stages_;
  bool trace_;
  std::vector<Event> events_;
  std::chrono::steady_clock::time_point start_;
};

double threadCpuSeconds();

}  // namespace citylod
