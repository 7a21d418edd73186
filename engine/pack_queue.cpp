// The pack queue: see pack_queue.h.
#include "engine/pack_queue.h"

#include <algorithm>

namespace citylod {

bool samePackOptions(const pack::PackOptions& a, const pack::PackOptions& b) {
  return a.gutter == b.gutter && a.sharedGutter == b.sharedGutter && a.maxPageSize == b.maxPageSize &&
         a.pageMultiple == b.pageMultiple && a.rotations == b.rotations && a.widthTrials == b.widthTrials &&
         a.useCuda == b.useCuda && a.threads == b.threads;
}

PackQueue::PackQueue(std::size_t maxBatch, std::chrono::microseconds linger)
    : maxBatch_(std::max<std::size_t>(1, maxBatch)), linger_(linger) {}

PackQueueStats PackQueue::stats() const {
  std::lock_guard lk(mu_);
  return stats_;
}

pack::PackResult PackQueue::pack(const std::vector<pack::Chart>& charts, const pack::PackOptions& options) {
  Request req;
  req.charts = &charts;
  req.options = options;
  std::unique_lock lk(mu_);
  pending_.push_back(&req);
  cv_.notify_all();
  while (!req.done) {
    if (leading_) {
      cv_.wait(lk);
      continue;
    }
    // Lead a batch: wait for more requests (bounded), then take those packed alike.
    leading_ = true;
    cv_.wait_for(lk, linger_, [&] { return pending_.size() >= maxBatch_; });
    std::vector<Request*> batch;
    const pack::PackOptions first = pending_.front()->options;
    for (auto it = pending_.begin(); it != pending_.end();) {
      if (samePackOptions((*it)->options, first)) {
        batch.push_back(*it);
        it = pending_.erase(it);
      } else {
        ++it;
      }
    }
    lk.unlock();
    std::vector<std::vector<pack::Chart>> sets;
    sets.reserve(batch.size());
    for (const Request* r : batch) sets.push_back(*r->charts);
    std::vector<pack::PackResult> results;
    std::exception_ptr error;
    const auto t0 = std::chrono::steady_clock::now();
    try {
      results = pack::packChartSets(sets, first);
      if (results.size() != batch.size()) throw std::runtime_error("pack queue: packChartSets returned a wrong count");
    } catch (...) {
      error = std::current_exception();
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    lk.lock();
    for (std::size_t i = 0; i < batch.size(); ++i) {
      if (error) batch[i]->error = error;
      else batch[i]->result = std::move(results[i]);
      batch[i]->done = true;
    }
    ++stats_.batches;
    stats_.sets += batch.size();
    stats_.largestBatch = std::max(stats_.largestBatch, batch.size());
    stats_.packSeconds += secs;
    leading_ = false;
    cv_.notify_all();
  }
  if (req.error) std::rethrow_exception(req.error);
  return std::move(req.result);
}

}  // namespace citylod
