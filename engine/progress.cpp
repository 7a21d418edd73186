#include "engine/progress.h"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "engine/profile.h"

namespace citylod {

namespace {

std::string mib(std::uint64_t bytes) {
  char b[32];
  std::snprintf(b, sizeof b, "%.0f", double(bytes) / 1048576.0);
  return b;
}

}  // namespace

Progress::Progress(Profiler* profiler, std::vector<std::string> names, std::uint64_t budgetBytes,
                   std::shared_ptr<spdlog::logger> log, ProgressOptions options)
    : profiler_(profiler), names_(std::move(names)), totals_(names_.size(), 0), budget_(budgetBytes),
      log_(std::move(log)), o_(std::move(options)) {
  tty_ = o_.tty < 0 ? ::isatty(STDERR_FILENO) == 1 : o_.tty == 1;
  if (o_.width <= 0) {
    const char* cols = std::getenv("COLUMNS");
    o_.width = cols ? std::max(40, std::atoi(cols)) : 120;
  }
  t0_ = now();
}

Progress::~Progress() = default;

double Progress::now() const {
  if (o_.clock) return o_.clock();
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void Progress::setTotal(std::size_t stage, std::uint64_t total) {
  if (stage < totals_.size()) totals_[stage] = total;
}

void Progress::tick(std::uint64_t inFlightBytes) {
  ProgressSample s;
  s.inFlightBytes = inFlightBytes;
  const RssNow rss = readRss();
  s.rssBytes = rss.resident;
  s.anonRssBytes = rss.anonymous;
  if (profiler_) {
    profiler_->sampleRss(0, std::size_t(inFlightBytes));
    for (const auto& p : profiler_->stages()) s.stages.push_back({p.items + p.skipped, 0, p.triangles, p.bytesIn});
  }
  observe(std::move(s));
}

void Progress::observe(ProgressSample s) {
  s.stages.resize(names_.size());
  for (std::size_t i = 0; i < names_.size(); ++i)
    if (s.stages[i].total == 0) s.stages[i].total = totals_[i];
  const double t = now();
  std::uint64_t done = 0, total = 0;
  for (const auto& st : s.stages) {
    done += std::min(st.done, st.total);
    total += st.total;
  }
  // Never backwards: a stage's total is known only when it starts (export's after lod), which
  // would make the share of all items done drop.
  if (total) shownFraction_ = std::max(shownFraction_, double(done) / double(total));
  history_.push_back({t, std::move(s)});
  while (history_.size() > 2 && history_[1].t <= t - o_.window) history_.pop_front();
  if (t - lastEmit_ >= (tty_ ? o_.redrawPeriod : o_.period)) {
    lastEmit_ = t;
    emit(false);
  }
}

void Progress::finish() {
  if (history_.empty()) return;
  emit(true);
}

void Progress::emit(bool final) {
  if (tty_) {
    std::string text = "\r" + bar(o_.width) + "\x1b[K";
    if (final) text += "\n";
    if (o_.write) o_.write(text, true);
    else {
      std::fputs(text.c_str(), stderr);
      std::fflush(stderr);
    }
    drewTty_ = !final;
    return;
  }
  const std::string l = (final ? "done: " : "") + line();
  if (o_.write) o_.write(l, false);
  else if (log_) log_->info("{}", l);
  else std::fprintf(stderr, "%s\n", l.c_str());
}

double Progress::rateOf(std::size_t stage, bool triangles) const {
  if (history_.empty() || stage >= names_.size()) return 0;
  auto val = [&](const Point& p) {
    const auto& st = p.s.stages[stage];
    return double(triangles ? st.triangles : st.done);
  };
  const Point& b = history_.back();
  if (history_.size() >= 2 && b.t - history_.front().t > 1e-9) {
    const Point& a = history_.front();
    return std::max(0.0, (val(b) - val(a)) / (b.t - a.t));
  }
  return b.t - t0_ > 1e-9 ? val(b) / (b.t - t0_) : 0.0;
}

double Progress::itemRate(std::size_t stage) const { return rateOf(stage, false); }

std::size_t Progress::runningStage() const {
  if (history_.empty() || names_.empty()) return 0;
  const auto& b = history_.back().s.stages;
  const auto& a = history_.front().s.stages;
  // The last stage that moved within the window and has work left; else the first with work left.
  for (std::size_t i = names_.size(); i-- > 0;)
    if (b[i].total > 0 && b[i].done < b[i].total && b[i].done > a[i].done) return i;
  for (std::size_t i = 0; i < names_.size(); ++i)
    if (b[i].total > 0 && b[i].done < b[i].total) return i;
  for (std::size_t i = names_.size(); i-- > 0;)
    if (b[i].total > 0) return i;
  return 0;
}
double Progress::triangleRate(std::size_t stage) const { return rateOf(stage, true); }

double Progress::stageEta(std::size_t stage) const {
  if (history_.empty() || stage >= names_.size()) return -1;
  const auto& st = history_.back().s.stages[stage];
  if (st.done >= st.total) return 0;
  const double r = itemRate(stage);
  return r > 0 ? double(st.total - st.done) / r : -1;
}

double Progress::eta() const {
  if (history_.empty()) return -1;
  double worst = 0;
  bool unknown = false;
  std::uint64_t done = 0, total = 0;
  for (std::size_t i = 0; i < names_.size(); ++i) {
    const auto& st = history_.back().s.stages[i];
    done += std::min(st.done, st.total);
    total += st.total;
    const double e = stageEta(i);
    if (e < 0) unknown = true;
    else worst = std::max(worst, e);
  }
  if (!unknown) return worst;
  // A stage with work left has no rate yet (lod before its first parent): fall back on the
  // share of all items done so far.
  const double elapsed = history_.back().t - t0_;
  if (done == 0 || total == 0 || elapsed <= 0) return -1;
  const double f = double(done) / double(total);
  return std::max(worst, elapsed * (1 - f) / f);
}

std::string Progress::formatDuration(double s) {
  if (s < 0 || !std::isfinite(s)) return "--:--";
  const auto t = std::uint64_t(std::llround(s));
  char b[32];
  if (t >= 3600) std::snprintf(b, sizeof b, "%llu:%02llu:%02llu", (unsigned long long)(t / 3600),
                               (unsigned long long)(t / 60 % 60), (unsigned long long)(t % 60));
  else std::snprintf(b, sizeof b, "%02llu:%02llu", (unsigned long long)(t / 60), (unsigned long long)(t % 60));
  return b;
}

std::string Progress::formatCount(double v) {
  const char* suffix[] = {"", "k", "M", "G", "T"};
  int k = 0;
  while (std::abs(v) >= 999.5 && k < 4) {
    v /= 1000;
    ++k;
  }
  char b[32];
  if (k == 0) std::snprintf(b, sizeof b, v < 10 && v != std::floor(v) ? "%.1f" : "%.0f", v);
  else std::snprintf(b, sizeof b, std::abs(v) < 9.995 ? "%.2f%s" : std::abs(v) < 99.95 ? "%.1f%s" : "%.0f%s", v, suffix[k]);
  return b;
}

std::string Progress::line() const {
  if (history_.empty()) return "progress: no sample";
  const auto& s = history_.back().s;
  std::uint64_t done = 0, total = 0;
  for (const auto& st : s.stages) {
    done += std::min(st.done, st.total);
    total += st.total;
  }
  std::string l = "progress " + std::to_string(total ? int(shownFraction_ * 100 + 1e-9) : 100) + "%";
  for (std::size_t i = 0; i < names_.size(); ++i) {
    const auto& st = s.stages[i];
    if (st.total == 0) continue;
    l += " | " + names_[i] + " " + std::to_string(st.done) + "/" + std::to_string(st.total);
    const double r = itemRate(i);
    if (r > 0) l += " " + formatCount(r) + "/s";
    const double tr = triangleRate(i);
    if (tr > 0) l += " " + formatCount(tr) + " tri/s";
  }
  l += " | in flight " + mib(s.inFlightBytes) + "/" + mib(budget_) + " MiB | rss " + mib(s.rssBytes) + " MiB" +
       (s.anonRssBytes ? " (anon " + mib(s.anonRssBytes) + ")" : std::string()) + " | " +
       formatDuration(history_.back().t - t0_) + " elapsed, ETA " + formatDuration(eta());
  return l;
}

std::string Progress::bar(int width) const {
  if (history_.empty()) return {};
  const auto& s = history_.back().s;
  std::uint64_t done = 0, total = 0;
  for (const auto& st : s.stages) {
    done += std::min(st.done, st.total);
    total += st.total;
  }
  const double f = total ? shownFraction_ : 1.0;
  std::string counts;
  for (std::size_t i = 0; i < names_.size(); ++i) {
    const auto& st = s.stages[i];
    if (st.total == 0) continue;
    counts += " " + names_[i] + " " + std::to_string(st.done) + "/" + std::to_string(st.total);
  }
  std::string rate;
  if (!names_.empty()) {  // the rate of the stage running now, not of the first one
    const std::size_t r = runningStage();
    const double tr = triangleRate(r);
    rate = " " + names_[r] + " " + (tr > 0 ? formatCount(tr) + " tri/s" : formatCount(itemRate(r)) + "/s");
  }
  char pct[16];
  std::snprintf(pct, sizeof pct, "%3d%%", int(f * 100));
  const std::string tail = std::string(" ") + pct + counts + " |" + rate + " | mem " + mib(s.inFlightBytes) + "/" +
                           mib(budget_) + " MiB rss " + mib(s.rssBytes) + " MiB | ETA " + formatDuration(eta());
  // The bar takes what is left, between 10 and 40 columns.
  const int barCols = std::clamp(width - int(tail.size()) - 2, 10, 40);
  const int filled = std::clamp(int(std::lround(f * barCols)), 0, barCols);
  std::string out = "[" + std::string(std::size_t(filled), '#') + std::string(std::size_t(barCols - filled), '.') + "]" + tail;
  if (int(out.size()) > width) out.resize(std::size_t(std::max(0, width)));
  return out;
}

}  // namespace citylod
