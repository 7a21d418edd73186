// The leaf phases' shared driver (see leaf_phase.h).
#include "engine/leaf_phase.h"

#include <algorithm>

#include "engine/core/record_io.h"

namespace citylod {

std::string LeafPayload::backupKey(const TileKey& key) const { return std::string(name()) + "/orig/" + record::keyHex(key); }

void LeafPayload::updateInfo(NodeInfo&, const Mesh&) const {}

LeafTiles::LeafTiles(TileStore& store, const LeafPayload& payload, std::vector<TileKey> leaves, Profiler& profiler,
                     std::size_t profilerStage, spdlog::logger& log)
    : store_(store), payload_(payload), keys_(std::move(leaves)), profiler_(profiler), profilerStage_(profilerStage), log_(log) {
  std::sort(keys_.begin(), keys_.end(), depthFirstLess);
  keys_.erase(std::unique(keys_.begin(), keys_.end()), keys_.end());
  tiles_.resize(keys_.size());
  for (std::size_t i = 0; i < keys_.size(); ++i) {
    index_[keys_[i]] = i;
    tiles_[i].key = keys_[i];
  }
}

std::size_t LeafTiles::fromBackupCount() const {
  return std::size_t(std::count_if(tiles_.begin(), tiles_.end(), [](const Tile& t) { return t.fromBackup; }));
}

void LeafTiles::scan(const std::function<void(std::size_t, const Mesh&)>& each, const std::vector<char>& local) {
  ReadTxn txn = store_.read();
  for (std::size_t i = 0; i < tiles_.size(); ++i) {
    Tile& s = tiles_[i];
    if (!local.empty() && !local[i]) {
      s.local = false;
      continue;
    }
    auto mesh = txn.getMesh(s.key, payload_.hashesTextures());
    if (!mesh) continue;
    s.present = true;  // an empty mesh too
    s.currentHash = s.originalHash = payload_.hash(*mesh);
    if (auto raw = txn.getMeta(payload_.backupKey(s.key))) {
      std::uint64_t written = 0, original = 0;
      if (payload_.decodeBackup(*raw, written, original, nullptr) && written == s.currentHash) {
        s.fromBackup = true;
        s.originalHash = original;
        s.backupBytes = raw->size();
      }
    }
    if (each) each(i, *mesh);
  }
}

Mesh LeafTiles::loadOriginal(const ReadTxn& txn, std::size_t i, bool withTextures) const {
  const Tile& s = tiles_[i];
  auto mesh = txn.getMesh(s.key, withTextures);
  if (!mesh) throw StoreError(std::string(payload_.name()) + ": mesh of " + s.key.name() + " disappeared");
  if (s.fromBackup) {
    const auto raw = txn.getMeta(payload_.backupKey(s.key));
    std::uint64_t written = 0, original = 0;
    if (!raw || !payload_.decodeBackup(*raw, written, original, &*mesh))
      throw StoreError(std::string(payload_.name()) + ": the backup of the original of " + s.key.name() + " is unreadable");
  }
  return std::move(*mesh);
}

void LeafTiles::commit(WriteTxn& w, std::size_t i, const Mesh& mesh, const Mesh& original, std::uint64_t newHash,
                       const std::string& doneHash) const {
  const Tile& s = tiles_[i];
  if (newHash != s.currentHash) {
    auto info = w.getNode(s.key);
    if (!info) throw StoreError(std::string(payload_.name()) + ": node " + s.key.name() + " disappeared");
    payload_.updateInfo(*info, mesh);
    w.putNode(*info, mesh);
    const std::string key = payload_.backupKey(s.key);
    if (newHash != s.originalHash) {
      w.putMeta(key, payload_.encodeBackup(original, s.originalHash, newHash));
      if (*payload_.stateKey() && !w.getMeta(payload_.stateKey())) w.putMeta(payload_.stateKey(), "1");
    } else if (w.getMeta(key)) {
      w.eraseMeta(key);  // the original is back: nothing of ours is stored
    }
  }
  w.eraseFailure(payload_.name(), s.key);
  if (!doneHash.empty()) w.putDone(payload_.name(), s.key, DoneRecord{doneHash, mesh.storedBytes(), 0, newHash});
}

std::size_t LeafTiles::restoreAll() {
  std::size_t restored = 0;
  for (std::size_t i = 0; i < tiles_.size(); ++i) {
    if (!tiles_[i].fromBackup || !tiles_[i].local) continue;
    const Mesh m = loadOriginal(store_.read(), i, true);
    store_.write([&](WriteTxn& w) {
      commit(w, i, m, m, tiles_[i].originalHash, "");
      w.eraseDone(payload_.name(), tiles_[i].key);
    });
    tiles_[i].currentHash = tiles_[i].originalHash;
    tiles_[i].fromBackup = false;
    ++restored;
  }
  return restored;
}

ExecutorStats LeafTiles::runJobs(const char* label, std::vector<Job> jobs, const BudgetOptions& budget, const Work& work) {
  if (jobs.empty()) return {};
  const std::string prefix = std::string(label) + " ";
  StageSpec spec{std::string(payload_.name()) + "-" + label, 0, [&](const Job& job) {
                   const std::size_t i = indexOf(job.key);
                   Profiler::Scope scope(profiler_, profilerStage_, std::string(payload_.name()) + " " + prefix + job.key.name());
                   work(job, i, scope);
                 }};
  StreamingExecutor exec({spec}, budget.memoryBytes, budget.threads);
  return exec.run(std::move(jobs));
}

LeafTiles::ApplyStats LeafTiles::apply(const ApplyPass& pass, const BudgetOptions& budget) {
  ApplyStats st;
  std::vector<std::string> doneHash(tiles_.size());
  std::vector<Job> jobs;
  {
    ReadTxn txn = store_.read();
    for (std::size_t i = 0; i < tiles_.size(); ++i) {
      if (!tiles_[i].present || !tiles_[i].local) continue;
      doneHash[i] = pass.doneHash(i);
      const auto d = txn.getDone(payload_.name(), keys_[i]);
      if (d && d->configHash == doneHash[i] && d->outputHash == tiles_[i].currentHash) {
        ++st.skipped;
        continue;
      }
      jobs.push_back(Job{0, keys_[i], pass.bytes(i), 0});
      st.largestJob = std::max(st.largestJob, jobs.back().bytes);
    }
  }
  std::mutex mu;
  st.exec = runJobs("apply", std::move(jobs), budget, [&](const Job& job, std::size_t i, Profiler::Scope& scope) {
    Mesh mesh = loadOriginal(store_.read(), i, true);
    const std::size_t bytesIn = mesh.storedBytes();
    const Mesh original = payload_.payloadOf(mesh);
    std::string problem;
    try {
      problem = pass.transform(i, mesh);
    } catch (const std::bad_alloc&) {
      throw;
    } catch (const StoreError&) {
      throw;
    } catch (const std::exception& e) {
      problem = e.what();
    }
    if (!problem.empty()) {
      // Left as it is (its current payload stays): a failure record names it.
      store_.write([&](WriteTxn& w) { w.putFailure(payload_.name(), keys_[i], problem); });
      log_.warn("{} {}: {}: {}", payload_.name(), job.key.name(), pass.leftAsIs, problem);
      std::lock_guard lk(mu);
      ++st.failed;
      scope.finish(bytesIn, 0, true, false);
      return;
    }
    const std::uint64_t newHash = payload_.hash(mesh);
    store_.write([&](WriteTxn& w) { commit(w, i, mesh, original, newHash, doneHash[i]); });
    std::lock_guard lk(mu);
    ++(newHash == tiles_[i].originalHash ? st.unchanged : st.changed);
    scope.finish(bytesIn, mesh.storedBytes(), false, false);
  });
  return st;
}

}  // namespace citylod
