#include "engine/scheduler.h"

#include <sys/resource.h>
#include <unistd.h>

#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <mutex>
#include <queue>
#include <thread>

#include <tbb/flow_graph.h>
#include <tbb/global_control.h>
#include <tbb/task_arena.h>

namespace citylod {

std::size_t currentRssBytes() {
  long pages = 0, rss = 0;
  if (FILE* f = std::fopen("/proc/self/statm", "r")) {
    if (std::fscanf(f, "%ld %ld", &pages, &rss) != 2) rss = 0;
    std::fclose(f);
  }
  return std::size_t(rss) * std::size_t(sysconf(_SC_PAGESIZE));
}

std::size_t peakRssBytes() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return std::size_t(ru.ru_maxrss) * 1024;
}

namespace {
struct ReadyOrder {
  bool operator()(const Job& a, const Job& b) const {  // true = a has lower priority
    if (a.stage != b.stage) return a.stage < b.stage;
    const auto ka = a.key.encode(), kb = b.key.encode();
    if (ka != kb) return ka > kb;
    return a.seq > b.seq;
  }
};
using Clock = std::chrono::steady_clock;
struct Ready {
  Job job;
  Clock::time_point since;
};
struct ReadyCmp {
  bool operator()(const Ready& a, const Ready& b) const { return ReadyOrder{}(a.job, b.job); }
};
}  // namespace

struct StreamingExecutor::Impl {
  std::vector<StageSpec> stages;
  std::size_t budget;
  unsigned threads;
  std::function<std::vector<Job>(const Job&)> complete;
  std::function<void()> tick;
  std::chrono::milliseconds tickPeriod{1000};

  mutable std::mutex mu;
  std::condition_variable cv;
  std::priority_queue<Ready, std::vector<Ready>, ReadyCmp> ready;
  std::size_t inFlight = 0;
  std::size_t inFlightJobs = 0;
  std::exception_ptr error;
  std::uint64_t seq = 0;
  ExecutorStats stats;
};

StreamingExecutor::StreamingExecutor(std::vector<StageSpec> stages, std::size_t budgetBytes, unsigned threads)
    : impl_(std::make_unique<Impl>()) {
  impl_->stages = std::move(stages);
  impl_->budget = budgetBytes;
  impl_->threads = threads ? threads : std::max(1u, std::thread::hardware_concurrency());
  impl_->stats.stageWaitSeconds.assign(impl_->stages.size(), 0.0);
}

StreamingExecutor::~StreamingExecutor() = default;

void StreamingExecutor::onComplete(std::function<std::vector<Job>(const Job&)> cb) { impl_->complete = std::move(cb); }

void StreamingExecutor::onTick(std::function<void()> cb, std::chrono::milliseconds period) {
  impl_->tick = std::move(cb);
  impl_->tickPeriod = period;
}

std::size_t StreamingExecutor::inFlightBytes() const {
  std::lock_guard lk(impl_->mu);
  return impl_->inFlight;
}

ExecutorStats StreamingExecutor::run(std::vector<Job> initial) {
  Impl& m = *impl_;
  // The admission loop runs on this thread and does no stage work, so every one of `threads`
  // arena slots goes to a TBB worker.
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, m.threads + 1);
  tbb::task_arena arena(int(m.threads), 0);

  {
    std::lock_guard lk(m.mu);
    const auto now = Clock::now();
    for (auto& j : initial) {
      j.seq = m.seq++;
      m.ready.push({j, now});
    }
  }

  std::unique_ptr<tbb::flow::graph> g;
  std::vector<std::unique_ptr<tbb::flow::function_node<Job, Job>>> nodes;
  std::unique_ptr<tbb::flow::function_node<Job, tbb::flow::continue_msg>> done;

  arena.execute([&] {
    g = std::make_unique<tbb::flow::graph>();
    done = std::make_unique<tbb::flow::function_node<Job, tbb::flow::continue_msg>>(
        *g, tbb::flow::serial, [&m](const Job& j) {
          std::vector<Job> next;
          bool failed;
          {
            std::lock_guard lk(m.mu);
            failed = bool(m.error);
          }
          if (!failed && m.complete) {
            try {
              next = m.complete(j);
            } catch (...) {
              std::lock_guard lk(m.mu);
              if (!m.error) m.error = std::current_exception();
            }
          }
          {
            std::lock_guard lk(m.mu);
            m.inFlight -= j.bytes;
            --m.inFlightJobs;
            const auto now = Clock::now();
            if (!m.error)
              for (auto& n : next) {
                n.seq = m.seq++;
                m.ready.push({n, now});
              }
          }
          m.cv.notify_all();
          return tbb::flow::continue_msg();
        });
    for (std::size_t s = 0; s < m.stages.size(); ++s) {
      const std::size_t conc = m.stages[s].concurrency ? m.stages[s].concurrency : std::size_t(tbb::flow::unlimited);
      nodes.push_back(std::make_unique<tbb::flow::function_node<Job, Job>>(*g, conc, [&m, s](const Job& j) {
        bool skip;
        {
          std::lock_guard lk(m.mu);
          skip = bool(m.error);
        }
        if (!skip) {
          try {
            m.stages[s].body(j);
          } catch (...) {
            std::lock_guard lk(m.mu);
            if (!m.error) m.error = std::current_exception();
          }
        }
        return j;
      }));
      tbb::flow::make_edge(*nodes.back(), *done);
    }
  });

  auto lastTick = Clock::now();
  for (;;) {
    std::unique_lock lk(m.mu);
    const bool have = !m.ready.empty();
    if (m.error && m.inFlightJobs == 0) break;
    if (!have && m.inFlightJobs == 0) break;
    bool admitted = false;
    if (have && !m.error) {
      const Ready& top = m.ready.top();
      if (m.inFlightJobs == 0 || m.inFlight + top.job.bytes <= m.budget) {
        Ready r = top;
        m.ready.pop();
        m.inFlight += r.job.bytes;
        ++m.inFlightJobs;
        m.stats.peakInFlightBytes = std::max(m.stats.peakInFlightBytes, m.inFlight);
        ++m.stats.jobs;
        const double waited = std::chrono::duration<double>(Clock::now() - r.since).count();
        m.stats.stageWaitSeconds[r.job.stage] += waited;
        lk.unlock();
        arena.execute([&] { nodes[r.job.stage]->try_put(r.job); });
        admitted = true;
      }
    }
    if (!admitted) {
      const auto t0 = Clock::now();
      const bool waitingForBudget = have && !m.error;
      m.cv.wait_for(lk, std::chrono::milliseconds(50));
      if (waitingForBudget) m.stats.budgetWaitSeconds += std::chrono::duration<double>(Clock::now() - t0).count();
      lk.unlock();
    }
    if (m.tick && Clock::now() - lastTick >= m.tickPeriod) {
      lastTick = Clock::now();
      m.tick();
    }
  }
  arena.execute([&] { g->wait_for_all(); });
  if (m.error) std::rethrow_exception(m.error);
  return m.stats;
}

}  // namespace citylod
