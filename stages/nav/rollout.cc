// A worker's rollouts: E environments stepped together for `rollout` steps,
// the A3C loss (GAE γ 0.99, τ 1, entropy 0.01; returns cut at episode ends,
// bootstrapped from the critic otherwise), the gradient clipped and pushed
// to the shared parameters (Hogwild).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "models/nn/losses.h"
#include "stages/nav/hogwild.h"

namespace zsnav::stages {

using models::Mat;
using pipeline::Status;
using F = Mat<float>;

double NowSeconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void CutCurveRow(Shared* sh, int64_t step) {
  const Window win = sh->window;
  sh->window = Window{};
  if (win.episodes == 0) return;
  CurveRow r;
  r.step = step, r.episodes = sh->episodes.load();
  r.reward = win.reward / double(win.episodes), r.success = 100.0 * win.success / double(win.episodes);
  r.length = win.length / double(win.episodes), r.seconds = sh->prior_seconds + NowSeconds() - sh->t0;
  r.a3c_loss = win.updates ? win.a3c / double(win.updates) : 0.0;
  for (const auto& st : win.stats) r.extra.emplace_back(st.name, st.count ? st.sum / double(st.count) : 0.0);
  sh->curve.push_back(r);
  if (!sh->opt->quiet)
    std::fprintf(stderr, "[train] step %lld/%lld  episodes %lld  reward %.3f  SR %.1f%%  length %.1f  %.0f steps/s\n",
                 (long long)r.step, (long long)sh->s.steps, (long long)r.episodes, r.reward, r.success, r.length,
                 double(step - sh->start_step) / std::max(1e-9, NowSeconds() - sh->t0));
}

void SetError(Shared* sh, Status s) {
  std::lock_guard<std::mutex> g(sh->err_mu);
  if (sh->error.ok()) sh->error = std::move(s);
  sh->stop = true;
}

namespace {

data::Episode NextEpisode(Shared* sh, Worker* w) {
  if (!sh->opt->episodes.empty()) {
    const auto& list = sh->opt->episodes;
    return list[size_t(w->fixed_next++ % int64_t(list.size()))];
  }
  return w->sampler->Next();
}

int Sample(const float* logits, pipeline::Rng* rng) {
  float m = logits[0];
  for (int k = 1; k < models::kNumActions; ++k) m = std::max(m, logits[k]);
  double p[models::kNumActions], z = 0;
  for (int k = 0; k < models::kNumActions; ++k) z += p[k] = std::exp(double(logits[k] - m));
  double u = rng->Uniform() * z;
  for (int k = 0; k < models::kNumActions - 1; ++k) {
    if (u < p[k]) return k;
    u -= p[k];
  }
  return models::kNumActions - 1;
}

// One rollout of one worker: steps, loss, gradient, Hogwild apply.
void Rollout(Shared* sh, Worker* w) {
  const NavWorld& world = *sh->world;
  const int E = sh->s.envs, T = sh->s.rollout;
  const models::NavShape shape = w->net->shape();
  models::NavNet& net = *w->net;
  ObsBatch batch;
  batch.Resize(E, shape, net.needs());
  F logits, values, all_logits(T * E, models::kNumActions), all_values(T * E, 1);
  std::vector<std::vector<uint8_t>> resets(size_t(T), std::vector<uint8_t>(size_t(E), 0));
  std::vector<float> rewards(size_t(T * E));
  std::vector<uint8_t> dones(size_t(T * E));
  std::vector<int> actions(size_t(T * E));
  auto fill = [&](int n) {
    const data::OfflineEnv& env = w->envs[size_t(n)];
    Status st = batch.Fill(w->reader.get(), world, n, env.episode().scene, env.state(), env.episode().target_class,
                           w->prev[size_t(n)]);
    if (!st.ok()) return SetError(sh, st), false;
    return true;
  };
  const models::NavObs obs = batch.obs();
  sh->adam->Pull(w->params);
  net.Begin(E, T, w->rollout.get());
  std::vector<int> started;
  for (int t = 0; t < T; ++t) {
    for (int n = 0; n < E; ++n) {
      data::OfflineEnv& env = w->envs[size_t(n)];
      if (env.done()) {
        const data::Episode ep = NextEpisode(sh, w);
        env.Reset(ep);
        started.push_back(ep.kind);
        net.BeginEpisode(n, w->state.get());
        w->prev[size_t(n)] = -1, w->returns[size_t(n)] = 0;
        resets[size_t(t)][size_t(n)] = 1;
      }
      if (!fill(n)) return;
    }
    net.Step(obs, w->state.get(), &logits, &values, w->rollout.get());
    all_logits.middleRows(t * E, E) = logits;
    all_values.middleRows(t * E, E) = values;
    for (int n = 0; n < E; ++n) {
      const int a = Sample(logits.row(n).data(), &w->rng);
      const data::StepResult res = w->envs[size_t(n)].Step(a);
      const size_t q = size_t(t * E + n);
      actions[q] = a, rewards[q] = res.reward, dones[q] = res.done;
      w->prev[size_t(n)] = a;
      w->returns[size_t(n)] += res.reward;
      if (res.done) {
        net.EndEpisode(n, w->state.get());
        std::lock_guard<std::mutex> g(sh->stats_mu);
        sh->window.episodes += 1;
        sh->window.reward += w->returns[size_t(n)];
        sh->window.success += res.success;
        sh->window.length += w->envs[size_t(n)].steps();
        sh->lengths.push_back(w->envs[size_t(n)].steps());
        sh->episodes += 1;
        sh->local_episodes += 1;
      }
    }
  }
  std::vector<models::NavStat> stats = net.TakeStats(w->state.get());
  // Bootstrap values of the environments still inside an episode.
  std::vector<float> bootstrap(size_t(E), 0.0f);
  bool any = false;
  for (int n = 0; n < E; ++n) any = any || !w->envs[size_t(n)].done();
  if (any) {
    for (int n = 0; n < E; ++n)
      if (!w->envs[size_t(n)].done() && !fill(n)) return;
    std::unique_ptr<models::NavState> peek = w->state->Clone();
    net.Begin(E, 1, w->boot.get(), w->rollout.get());
    net.Step(obs, peek.get(), &logits, &values, w->boot.get());
    for (int n = 0; n < E; ++n)
      if (!w->envs[size_t(n)].done()) bootstrap[size_t(n)] = values(n, 0);
  }
  // The A3C loss per environment and episode segment, averaged over environments.
  F dlogits = F::Zero(T * E, models::kNumActions), dvalues = F::Zero(T * E, 1);
  models::A3cOptions ao;
  double total = 0;
  for (int n = 0; n < E; ++n) {
    int t0 = 0;
    for (int t = 0; t < T; ++t) {
      const bool end = dones[size_t(t * E + n)];
      if (!end && t < T - 1) continue;
      const int len = t - t0 + 1;
      F lo(len, models::kNumActions), va(len, 1), dl, dv;
      std::vector<int> acts(static_cast<size_t>(len));
      std::vector<float> rews(static_cast<size_t>(len));
      for (int k = 0; k < len; ++k) {
        const int q = (t0 + k) * E + n;
        lo.row(k) = all_logits.row(q), va(k, 0) = all_values(q, 0);
        acts[size_t(k)] = actions[size_t(q)], rews[size_t(k)] = rewards[size_t(q)];
      }
      total += models::A3cLoss(lo, va, acts, rews, end ? 0.0f : bootstrap[size_t(n)], ao, &dl, &dv).total;
      for (int k = 0; k < len; ++k) {
        const int q = (t0 + k) * E + n;
        dlogits.row(q) = dl.row(k) / float(E), dvalues(q, 0) = dv(k, 0) / float(E);
      }
      t0 = t + 1;
    }
  }
  const int64_t step = sh->steps.load();
  if (!std::isfinite(total)) {
    SetError(sh, Status::DataError("step " + std::to_string(step) + ": non-finite A3C loss (worker " +
                                   std::to_string(w->id) + "). Hint: lower the learning rate."));
    return;
  }
  for (auto* p : w->params) p->ZeroGrad();
  net.Backward(*w->rollout, dlogits, dvalues, resets);
  // The norm is non-finite exactly when a gradient is; only then look for it.
  if (!std::isfinite(models::ClipGradNorm(w->params, sh->s.clip))) {
    Status fin = models::CheckFiniteGradients(w->params, step);
    SetError(sh, fin.ok() ? Status::DataError("step " + std::to_string(step) + ": non-finite gradient norm") : fin);
    return;
  }
  sh->adam->Push(w->params);
  w->steps += int64_t(T) * E, w->updates += 1;
  sh->steps += int64_t(T) * E * sh->ranks;
  sh->updates += 1;
  {
    std::lock_guard<std::mutex> g(sh->stats_mu);
    sh->kinds.insert(sh->kinds.end(), started.begin(), started.end());
    sh->window.a3c += total / double(E), sh->window.updates += 1;
    if (sh->window.stats.size() != stats.size()) {
      sh->window.stats = stats;
    } else {
      for (size_t k = 0; k < stats.size(); ++k)
        sh->window.stats[k].sum += stats[k].sum, sh->window.stats[k].count += stats[k].count;
    }
  }
}

}  // namespace

void RunWorker(Shared* sh, Worker* w) {
  while (!sh->stop) {
    {
      std::unique_lock<std::mutex> l(sh->pause_mu);
      if (sh->pause_requested) {
        ++sh->parked;
        sh->pause_cv.notify_all();
        sh->pause_cv.wait(l, [&] { return !sh->pause_requested; });
        --sh->parked;
      }
    }
    if (sh->steps.load() >= sh->s.steps) break;
    Rollout(sh, w);
    const int64_t step = sh->steps.load();
    if (step >= sh->s.steps) continue;  // the main thread writes the last row and checkpoint
    {
      std::lock_guard<std::mutex> g(sh->stats_mu);
      if (step >= sh->next_log) {
        CutCurveRow(sh, step);
        sh->next_log = (step / sh->log_every + 1) * sh->log_every;
      }
    }
    if (sh->ranks > 1) {  // checkpoints fall on syncs
      std::lock_guard<std::mutex> l(sh->pause_mu);
      if (step >= sh->next_sync && !sh->pause_requested) sh->pause_requested = true;
    } else if (sh->checkpoints) {
      std::lock_guard<std::mutex> l(sh->pause_mu);
      if (step >= sh->next_ckpt && !sh->pause_requested) sh->pause_requested = true;
    }
  }
  std::lock_guard<std::mutex> l(sh->pause_mu);
  ++sh->finished;
  sh->pause_cv.notify_all();
}

}  // namespace zsnav::stages
