// The streaming executor: a oneTBB flow graph of stage nodes, fed by an admission loop that
// holds the in-flight working set under a byte budget.
//
//   admission (caller's thread)  --try_put-->  stage node k (function_node, concurrency c_k)
//        ^                                            |
//        |  follow-up jobs                            v
//        +------------------------------  completion (serial function_node)
//
// Every job states its working-set estimate; the admission loop starts a job only when the
// estimates of all jobs in flight plus its own fit the budget (a job larger than the whole
// budget runs alone). Ready jobs of later stages go first (they finish work and free memory),
// then depth-first key order. Completion callbacks create follow-up jobs (a parent whose
// children are all done, an export after a build), so downstream work starts while upstream
// work is still running.
#pragma once

#include <chrono>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "engine/core/tile_key.h"

namespace citylod {

struct Job {
  std::uint32_t stage = 0;   ///< index into the executor's stages
  TileKey key;
  std::size_t bytes = 0;     ///< working-set estimate while it runs
  std::uint64_t seq = 0;     ///< set by the executor (admission order)
};

struct StageSpec {
  std::string name;
  std::size_t concurrency = 0;  ///< 0 = unlimited (bounded by threads and budget)
  /// The work. Runs on a TBB worker. Throwing stops the run (environment errors only:
  /// bad input is reported by the body and does not throw).
  std::function<void(const Job&)> body;
};

struct ExecutorStats {
  std::size_t peakInFlightBytes = 0;  ///< largest sum of admitted estimates
  std::size_t jobs = 0;
  double budgetWaitSeconds = 0;       ///< time ready jobs waited for budget
  std::vector<double> stageWaitSeconds;  ///< per stage: time its jobs waited between ready and start
};

class StreamingExecutor {
 public:
  StreamingExecutor(std::vector<StageSpec> stages, std::size_t budgetBytes, unsigned threads);
  ~StreamingExecutor();

  /// Called on the serial completion node after each job; returns follow-up jobs.
  void onComplete(std::function<std::vector<Job>(const Job&)> callback);
  /// Called about every `period` on the admission thread (progress lines, RSS sampling).
  void onTick(std::function<void()> callback, std::chrono::milliseconds period);

  /// Runs `initial` and everything they lead to; returns when all are done. Rethrows the
  /// first exception a stage body threw (after in-flight jobs finish; nothing new starts).
  ExecutorStats run(std::vector<Job> initial);

  /// Current sum of admitted estimates (for tests and progress).
  std::size_t inFlightBytes() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Resident set size of this process now, bytes (from /proc/self/statm).
std::size_t currentRssBytes();
/// Peak resident set size of this process so far, bytes (getrusage).
std::size_t peakRssBytes();

}  // namespace citylod
