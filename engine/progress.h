// Progress of a build: per stage done/total, rate (items/s, triangles/s or MB/s), ETA, bytes in
// flight against the budget, RSS.
//
// On a terminal (stderr is a TTY) one line is redrawn in place ("\r...\x1b[K") at most every
// `redrawPeriod`; otherwise a plain log line is written every `period`. The numbers come from
// the run's Profiler (items + skipped = done, triangles, bytes in), so the pipeline only sets
// the totals and calls tick() from the executor's tick:
//
//   Progress progress(&c.profiler, {"ingest", "lod", "export"}, cfg.budget.memoryBytes, log);
//   progress.setTotal(kIngest, n) ...;
//   exec.onTick([&] { progress.tick(exec.inFlightBytes()); }, std::chrono::milliseconds(250));
//   ... exec.run(...);  progress.finish();
//
// Rates are measured over a sliding window (default 30 s) of the samples; the ETA of a stage
// is its remaining items over its rate, and the run's ETA the largest of the stages' (unknown,
// "--:--", while a stage with work left has no rate yet).
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace spdlog {
class logger;
}

namespace citylod {

class Profiler;

struct ProgressOptions {
  double period = 10;        ///< seconds between plain log lines (not a TTY); default 10
  double redrawPeriod = 0.2; ///< seconds between redraws of the TTY line; default 0.2
  double window = 30;        ///< seconds of history the rates are measured over; default 30
  int tty = -1;              ///< 1 redraw a bar, 0 plain lines, -1 detect (isatty(stderr)); default -1
  int width = 0;             ///< TTY line width in columns; 0 = $COLUMNS or 120; default 0
  /// Seconds on a monotonic clock; empty = steady_clock (tests inject a fake clock).
  std::function<double()> clock;
  /// Where text goes: (text, redraw). redraw = true: the TTY line (no newline, starts with
  /// "\r"); false: one log line without newline. Empty = stderr (TTY) / the logger (lines).
  std::function<void(const std::string&, bool)> write;
};

/// One observation of the run (what tick() reads from the profiler and the executor).
struct ProgressSample {
  struct Stage {
    std::uint64_t done = 0;       ///< items finished (including skipped ones)
    std::uint64_t total = 0;      ///< items this run will do; 0 = stage not run
    std::uint64_t triangles = 0;  ///< triangles consumed so far
    std::uint64_t bytesIn = 0;    ///< bytes consumed so far
  };
  std::vector<Stage> stages;
  std::uint64_t inFlightBytes = 0;
  std::uint64_t rssBytes = 0;
  std::uint64_t anonRssBytes = 0;  ///< anonymous part of rssBytes (heap); 0 = not known
};

class Progress {
 public:
  /// `profiler` may be null (then feed observe() directly); `log` may be null (lines go to stderr).
  Progress(Profiler* profiler, std::vector<std::string> stageNames, std::uint64_t budgetBytes,
           std::shared_ptr<spdlog::logger> log, ProgressOptions options = {});
  ~Progress();

  void setTotal(std::size_t stage, std::uint64_t total);

  /// Reads the profiler and the RSS, samples RSS into the profiler, and draws if due.
  void tick(std::uint64_t inFlightBytes);
  /// Records a sample at the clock's now and draws if due (tick() without the profiler).
  void observe(ProgressSample sample);
  /// Draws the final state (a newline after the TTY line).
  void finish();

  /// Rate of `stage` in items/s over the window (0 when unknown).
  double itemRate(std::size_t stage) const;
  /// Triangles/s of `stage` over the window (0 when unknown).
  double triangleRate(std::size_t stage) const;
  /// The stage running now: the last one that moved within the window and has work left (else
  /// the first with work left); the TTY bar shows its rate.
  std::size_t runningStage() const;
  /// Seconds until `stage` is done at its rate; 0 when done; < 0 when unknown.
  double stageEta(std::size_t stage) const;
  /// Seconds until the run is done (largest stage ETA); < 0 when unknown.
  double eta() const;

  /// The plain log line of the last sample ("progress 42% | ingest 12/144 3.1/s ...").
  std::string line() const;
  /// The TTY line of the last sample, at most `width` columns (a bar and the main numbers).
  std::string bar(int width) const;

  /// "1:02:03", "02:03", "--:--" for negative seconds.
  static std::string formatDuration(double seconds);
  /// "12.3k", "4.5M", "950" (SI, 3 significant digits).
  static std::string formatCount(double v);

 private:
  struct Point {
    double t;
    ProgressSample s;
  };
  double now() const;
  void emit(bool final);
  double rateOf(std::size_t stage, bool triangles) const;

  Profiler* profiler_;
  std::vector<std::string> names_;
  std::vector<std::uint64_t> totals_;
  std::uint64_t budget_;
  std::shared_ptr<spdlog::logger> log_;
  ProgressOptions o_;
  bool tty_ = false;
  double t0_ = 0, lastEmit_ = -1e300;
  std::deque<Point> history_;
  bool drewTty_ = false;
  double shownFraction_ = 0;  ///< the share of all items done, as shown: never decreases
};

}  // namespace citylod
