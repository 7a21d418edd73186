#include "engine/profile.h"

#include <pthread.h>
#include <time.h>

#include <functional>
#include <thread>

namespace citylod {

double threadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + double(ts.tv_nsec) * 1e-9;
}

Profiler::Profiler(std::vector<std::string> names, bool trace) : trace_(trace), start_(std::chrono::steady_clock::now()) {
  for (auto& n : names) stages_.push_back(StageProfile{std::move(n)});
}

Profiler::Scope::Scope(Profiler& p, std::size_t stage, std::string label)
    : p_(p), stage_(stage), label_(std::move(label)), t0_(std::chrono::steady_clock::now()), cpu0_(threadCpuSeconds()) {}

void Profiler::Scope::finish(std::uint64_t in, std::uint64_t out, bool failed, bool skipped) {
  if (finished_) return;
  finished_ = true;
  const auto t1 = std::chrono::steady_clock::now();
  const double wall = std::chrono::duration<double>(t1 - t0_).count();
  const double cpu = threadCpuSeconds() - cpu0_;
  std::lock_guard lk(p_.mu_);
  auto& s = p_.stages_[stage_];
  if (skipped) {
    ++s.skipped;
    return;
  }
  ++s.items;
  if (failed) ++s.failed;
  s.bytesIn += in;
  s.bytesOut += out;
  s.wallSeconds += wall;
  s.cpuSeconds += cpu;
  if (p_.trace_) {
    p_.events_.push_back({label_, s.name,
                          std::chrono::duration<double, std::micro>(t0_ - p_.start_).count(), wall * 1e6,
                          std::hash<std::thread::id>{}(std::this_thread::get_id()) % 100000});
  }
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

nlohmann::json Profiler::traceJson() const {
  std::lock_guard lk(mu_);
  if (!trace_) return nullptr;
  nlohmann::json ev = nlohmann::json::array();
  for (const auto& e : events_)
    ev.push_back({{"name", e.name}, {"cat", e.cat}, {"ph", "X"}, {"ts", e.tsMicros}, {"dur", e.durMicros},
                  {"pid", 1}, {"tid", e.tid}});
  return {{"traceEvents", ev}, {"displayTimeUnit", "ms"}};
}

}  // namespace citylod
