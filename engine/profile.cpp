#include "engine/profile.h"

#include <pthread.h>
#include <time.h>

#include <unistd.h>

#include <algorithm>
#include <cstdio>

namespace citylod {

double threadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + double(ts.tv_nsec) * 1e-9;
}

RssNow readRss() {
  RssNow r;
  long pages = 0, res = 0, shared = 0;
  if (FILE* f = std::fopen("/proc/self/statm", "r")) {
    if (std::fscanf(f, "%ld %ld %ld", &pages, &res, &shared) != 3) res = shared = 0;
    std::fclose(f);
  }
  const auto page = std::size_t(sysconf(_SC_PAGESIZE));
  r.resident = std::size_t(res) * page;
  r.anonymous = std::size_t(std::max(0L, res - shared)) * page;
  return r;
}

Profiler::Profiler(std::vector<std::string> names, bool trace) : trace_(trace), start_(std::chrono::steady_clock::now()) {
  for (auto& n : names) stages_.push_back(StageProfile{std::move(n)});
  inFlight_.assign(stages_.size(), 0);
}

double Profiler::elapsedSeconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Profiler::noteRssLocked(std::size_t rss, std::size_t anon) {
  for (std::size_t s = 0; s < stages_.size(); ++s)
    if (inFlight_[s] > 0) {
      stages_[s].peakRssBytes = std::max<std::uint64_t>(stages_[s].peakRssBytes, rss);
      stages_[s].peakAnonRssBytes = std::max<std::uint64_t>(stages_[s].peakAnonRssBytes, anon);
    }
}

std::uint32_t Profiler::threadIndexLocked(std::thread::id id) {
  auto [it, inserted] = threads_.try_emplace(id, std::uint32_t(threads_.size() + 1));
  return it->second;
}

Profiler::Scope::Scope(Profiler& p, std::size_t stage, std::string label)
    : p_(p), stage_(stage), label_(std::move(label)), t0_(std::chrono::steady_clock::now()), cpu0_(threadCpuSeconds()) {
  const RssNow rss = readRss();
  std::lock_guard lk(p_.mu_);
  auto& s = p_.stages_[stage_];
  ++p_.inFlight_[stage_];
  s.maxConcurrent = std::max(s.maxConcurrent, p_.inFlight_[stage_]);
  p_.noteRssLocked(rss.resident, rss.anonymous);
}

void Profiler::Scope::finish(std::uint64_t in, std::uint64_t out, bool failed, bool skipped) {
  if (finished_) return;
  finished_ = true;
  const auto t1 = std::chrono::steady_clock::now();
  const double wall = std::chrono::duration<double>(t1 - t0_).count();
  const double cpu = threadCpuSeconds() - cpu0_;
  const RssNow rss = readRss();
  std::lock_guard lk(p_.mu_);
  p_.noteRssLocked(rss.resident, rss.anonymous);  // still counted in flight: the job's memory is live until here
  --p_.inFlight_[stage_];
  auto& s = p_.stages_[stage_];
  if (skipped) {
    ++s.skipped;
    return;
  }
  ++s.items;
  if (failed) ++s.failed;
  s.bytesIn += in;
  s.bytesOut += out;
  s.triangles += triangles_;
  s.wallSeconds += wall;
  s.cpuSeconds += cpu;
  const double startS = std::chrono::duration<double>(t0_ - p_.start_).count();
  const double endS = std::chrono::duration<double>(t1 - p_.start_).count();
  if (s.firstStartSeconds < 0 || startS < s.firstStartSeconds) s.firstStartSeconds = startS;
  s.lastEndSeconds = std::max(s.lastEndSeconds, endS);
  if (p_.trace_)
    p_.events_.push_back({label_, s.name, startS * 1e6, wall * 1e6, p_.threadIndexLocked(std::this_thread::get_id()), in, out,
                          failed});
}

Profiler::Scope::~Scope() { finish(0, 0, false, false); }

std::vector<StageProfile> Profiler::stages() const {
  std::lock_guard lk(mu_);
  return stages_;
}

void Profiler::setWait(std::size_t stage, double seconds) {
  std::lock_guard lk(mu_);
  stages_[stage].waitSeconds = seconds;
}

void Profiler::sampleRss(std::size_t rss, std::size_t inFlightBytes) {
  std::size_t anon = rss;
  if (rss == 0) {
    const RssNow now = readRss();
    rss = now.resident;
    anon = now.anonymous;
  }
  const double ts = elapsedSeconds() * 1e6;
  std::lock_guard lk(mu_);
  noteRssLocked(rss, anon);
  if (trace_)
    counters_.push_back({ts, double(rss) / 1048576.0, double(anon) / 1048576.0, double(inFlightBytes) / 1048576.0});
}

nlohmann::json Profiler::stagesJson() const {
  std::lock_guard lk(mu_);
  nlohmann::json st = nlohmann::json::array();
  for (const auto& p : stages_)
    st.push_back({{"name", p.name}, {"items", p.items}, {"skipped", p.skipped}, {"failed", p.failed},
                  {"bytes_in", p.bytesIn}, {"bytes_out", p.bytesOut}, {"triangles", p.triangles},
                  {"wall_seconds", p.wallSeconds}, {"cpu_seconds", p.cpuSeconds}, {"wait_seconds", p.waitSeconds},
                  {"peak_rss_bytes", p.peakRssBytes}, {"peak_anon_rss_bytes", p.peakAnonRssBytes},
                  {"max_concurrent", p.maxConcurrent},
                  {"first_start_seconds", p.firstStartSeconds}, {"last_end_seconds", p.lastEndSeconds}});
  return st;
}

nlohmann::json Profiler::traceJson() const {
  std::lock_guard lk(mu_);
  if (!trace_) return nullptr;
  nlohmann::json ev = nlohmann::json::array();
  ev.push_back({{"name", "process_name"}, {"ph", "M"}, {"pid", 1}, {"tid", 0}, {"args", {{"name", "citylod build"}}}});
  ev.push_back({{"name", "thread_name"}, {"ph", "M"}, {"pid", 1}, {"tid", 0}, {"args", {{"name", "memory"}}}});
  for (const auto& [id, idx] : threads_)
    ev.push_back({{"name", "thread_name"}, {"ph", "M"}, {"pid", 1}, {"tid", idx},
                  {"args", {{"name", "worker " + std::to_string(idx)}}}});
  for (const auto& e : events_)
    ev.push_back({{"name", e.name}, {"cat", e.cat}, {"ph", "X"}, {"ts", e.tsMicros}, {"dur", e.durMicros},
                  {"pid", 1}, {"tid", e.tid},
                  {"args", {{"bytes_in", e.bytesIn}, {"bytes_out", e.bytesOut}, {"failed", e.failed}}}});
  for (const auto& c : counters_)
    ev.push_back({{"name", "memory"}, {"ph", "C"}, {"ts", c.tsMicros}, {"pid", 1}, {"tid", 0},
                  {"args", {{"rss_MiB", c.rssMiB}, {"rss_anon_MiB", c.anonMiB}, {"in_flight_MiB", c.inFlightMiB}}}});
  return {{"traceEvents", ev}, {"displayTimeUnit", "ms"}};
}

}  // namespace citylod
