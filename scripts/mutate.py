#!/usr/bin/env python
"""Mutation testing by hand: plant one-line plausible bugs and check that the matching tests fail.

Each entry of :data:`MUTATIONS` names a file, an exact line fragment of it, its replacement, the
tests a developer would run after touching that code, and what the bug would mean. For each one
the script applies it to a private copy of the repository (the files git tracks, plus untracked
ones it does not ignore), runs those tests there with ``PYTHONPATH`` pointing at the copy (so an
editable install elsewhere does not win), and records whether they failed (*caught*) or passed
(*survived*). The working tree is never modified.

* An original text that is not found exactly once is an **error**, not a survivor: the list must
  follow the code, not rot silently.
* Before any mutation, every distinct test selection runs once unmutated (``--skip-baseline`` to
  skip): a selection that already fails would "catch" every mutation, so those mutations are
  reported as errors.
* A mutation that survives on purpose carries a ``why_survives`` note (what it changes that no
  test pins, and why that is acceptable); unexplained survivors make the exit status 1.

Not part of CI (it takes minutes). Usage::

    python scripts/mutate.py                 # every mutation; prints the table and the share caught
    python scripts/mutate.py --list          # the mutations, without running anything
    python scripts/mutate.py --check         # every mutation applies exactly once (no tests run)
    python scripts/mutate.py --only sac-actor-q-sign meta-coef-sign
    python scripts/mutate.py --timeout 120 --python /path/to/venv/bin/python
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutation:
    id: str
    file: str  # relative to the repository root
    original: str  # exact text, found exactly once in the file
    replacement: str
    tests: tuple[str, ...]  # pytest arguments: files or node ids
    description: str
    why_survives: Optional[str] = None  # set when the mutation is known to survive, and why that is acceptable


def M(id, file, original, replacement, tests, description, why_survives=None) -> Mutation:  # noqa: N802, A002
    return Mutation(id, file, original, replacement, tuple(tests), description, why_survives)


SAC_TESTS = ("tests/agent/test_sac.py", "tests/agent/test_learning.py::test_klsac_learns_to_push_right",
             "tests/agent/test_learning.py::test_learn_acts_from_the_prior_for_exactly_learning_starts_steps",
             "tests/agent/test_rederive.py", "tests/agent/test_kl_coefficients.py")  # fmt: skip
META_TESTS = ("tests/agent/test_learning.py::test_meta_learner_reaches_both_goals_in_posterior_mode",
              "tests/agent/test_kl_coefficients.py", "tests/agent/test_rederive.py")  # fmt: skip
GQ_TESTS = ("tests/agent/test_gqvae.py", "tests/agent/test_rederive.py")
BUFFER_TESTS = ("tests/agent/test_task_buffers.py",)
ADAPT_TESTS = ("tests/agent/test_infer_context.py", "tests/agent/test_kl_coefficients.py", "tests/agent/test_adapt.py")
REPORT_TESTS = ("tests/test_report.py",)
WEAK_SPOT_TESTS = ("tests/agent/test_weak_spots.py",)

KITCHEN_CREDIT_TESTS = tuple(f"tests/test_kitchen_env.py::{t}" for t in (
    "test_in_order_completion_credits_each_once_and_terminates", "test_out_of_order_completion_waits_for_earlier_subtasks",
    "test_a_later_subtask_undone_before_its_turn_does_not_count", "test_completion_uses_frankakitchens_threshold"))  # fmt: skip
SKILL_DATA_TESTS = ("tests/agent/test_skills.py::test_chunks_stay_inside_one_episode", "tests/agent/test_high_level_transitions.py")
COLLECT_TESTS = ("tests/agent/test_collect.py", "tests/agent/test_high_level_transitions.py")

MUTATIONS: list[Mutation] = [
    # ------------------------------------------------------------------ KL-regularised SAC (rl/)
    M("sac-actor-q-sign", "dcmrl_agent/rl/sac.py",
      "actor_loss = (alpha * kl - q_pi).mean()", "actor_loss = (alpha * kl + q_pi).mean()",
      SAC_TESTS, "KL-SAC's actor minimises Q instead of maximising it"),
    M("sac-target-current-prior", "dcmrl_agent/rl/sac.py",
      "next_kl = kl_diag_gaussians(next_mean, next_log_std, prior_mean_next, prior_log_std_next)[:, None]",
      "next_kl = kl_diag_gaussians(next_mean, next_log_std, prior_mean, prior_log_std)[:, None]",
      SAC_TESTS, "the critic target's KL uses the prior of the current observation, not the next one"),
    M("sac-coef-sign", "dcmrl_agent/rl/sac.py",
      "kl_coef_loss = self.log_kl_coef * (c.target_kl - kl_mean)", "kl_coef_loss = self.log_kl_coef * (kl_mean - c.target_kl)",
      SAC_TESTS, "KL-SAC's coefficient loss has the wrong sign (alpha shrinks while the KL is too high)"),
    M("sac-target-max", "dcmrl_agent/rl/sac.py",
      "next_q = self.critic_target(torch.cat([next_features, next_z], -1)).amin(0)",
      "next_q = self.critic_target(torch.cat([next_features, next_z], -1)).amax(0)",
      SAC_TESTS, "the target takes the maximum of the twin critics (over-estimation)"),
    M("sac-no-done-mask", "dcmrl_agent/rl/sac.py",
      "target = batch.rewards + c.gamma * (1.0 - batch.terminated) * (next_q - alpha * next_kl)",
      "target = batch.rewards + c.gamma * (next_q - alpha * next_kl)",
      SAC_TESTS, "the target bootstraps through terminal transitions"),
    M("sac-kl-clip-off", "dcmrl_agent/rl/sac.py",
      "next_kl = next_kl.clamp(max=c.kl_clip)", "next_kl = next_kl.clamp(max=10 * c.kl_clip)",
      SAC_TESTS, "the target's KL clip is ten times too loose"),
    M("replay-ring-stuck", "dcmrl_agent/rl/replay.py",
      "self.pos = (self.pos + 1) % self.capacity", "self.pos = min(self.pos + 1, self.capacity - 1)",
      ("tests/agent/test_sac.py",), "a full replay buffer overwrites its last row forever instead of the oldest"),
    M("nets-kl-logstd-sign", "dcmrl_agent/common/nets.py",
      "return (0.5 * (var_ratio + mahal - 1.0) - (log_std_q - log_std_p)).sum(-1)",
      "return (0.5 * (var_ratio + mahal - 1.0) + (log_std_q - log_std_p)).sum(-1)",
      ("tests/agent/test_nets.py",), "the analytic Gaussian KL's log-ratio term has the wrong sign"),
    M("sac-learn-warmup-off-by-one", "dcmrl_agent/rl/sac.py",
      "action = agent.act_prior(obs) if step < c.learning_starts else agent.act(obs)",
      "action = agent.act_prior(obs) if step <= c.learning_starts else agent.act(obs)",
      SAC_TESTS, "learn() acts from the prior one step longer than learning_starts"),
    M("sb3-gamma-dropped", "dcmrl_agent/baselines/sac.py",
      "gamma=c.gamma,", "gamma=0.99,",
      ("tests/agent/test_learning.py::test_sb3_sac_baseline_learns_to_push_right",), "the SAC baseline ignores the configured discount"),
    # ------------------------------------------------------------------ meta-training (meta/)
    M("meta-actor-q-sign", "dcmrl_agent/meta/actor_critic.py",
      "actor_loss = (alpha * kl - q_pi).mean()", "actor_loss = (alpha * kl + q_pi).mean()",
      META_TESTS, "the meta-learner's actor minimises Q"),
    M("meta-target-current-prior", "dcmrl_agent/meta/actor_critic.py",
      "next_kl = kl_diag_gaussians(nm, nls, pm_next, pls_next)[..., None]",
      "next_kl = kl_diag_gaussians(nm, nls, pm_now, pls_now)[..., None]",
      META_TESTS, "the meta critic target's KL uses the prior of the current observation"),
    M("meta-policy-coefs-swapped", "dcmrl_agent/meta/losses.py",
      'alpha = torch.where(is_prior, coefs["policy_prior"], coefs["policy_post"])[:, None]',
      'alpha = torch.where(is_prior, coefs["policy_post"], coefs["policy_prior"])[:, None]',
      META_TESTS, "prior-mode tasks are penalised with the posterior-mode policy KL coefficient and vice versa"),
    M("meta-encoder-coefs-swapped", "dcmrl_agent/meta/losses.py",
      'beta = torch.where(is_prior, coefs["enc_prior"], coefs["enc_post"])',
      'beta = torch.where(is_prior, coefs["enc_post"], coefs["enc_prior"])',
      META_TESTS, "the encoder's KL coefficients are swapped between the modes"),
    M("meta-coef-sign", "dcmrl_agent/meta/losses.py",
      "gap = target - kl\n", "gap = kl - target\n",
      META_TESTS, "every meta-training KL coefficient moves away from its target"),
    M("meta-coefs-decrease", "dcmrl_agent/meta/losses.py",
      "(gap.clamp(max=0.0) if c.kl_coefs_increase_only else gap)", "gap",
      META_TESTS + ("tests/agent/test_fidelity.py",), "the meta-training KL coefficients also fall (the code's only rise)"),
    M("meta-context-per-task", "dcmrl_agent/meta/losses.py",
      'if c.context_sample == "transition":', 'if c.context_sample == "never":',
      META_TESTS + ("tests/agent/test_fidelity.py",), "one context sample per task in an update (the code: one per transition)"),
    M("meta-coef-kl-of-other-mode", "dcmrl_agent/meta/losses.py",
      "(agent.log_policy_prior, c.policy_prior_target, kl_pol_prior),",
      "(agent.log_policy_prior, c.policy_prior_target, kl_pol_post),",
      META_TESTS, "the prior-mode policy coefficient is steered by the posterior-mode KL"),
    M("meta-coef-target-of-other-mode", "dcmrl_agent/meta/losses.py",
      "(agent.log_enc_post, c.enc_post_target, kl_enc_post),",
      "(agent.log_enc_post, c.enc_prior_target, kl_enc_post),",
      META_TESTS, "the posterior-mode encoder coefficient steers toward the prior-mode target"),
    M("meta-contrastive-unweighted", "dcmrl_agent/meta/losses.py",
      "total = total + c.contrastive_weight * ctr", "total = total + ctr",
      META_TESTS, "the triplet loss enters the total without its weight"),
    M("meta-context-target-own-stats", "dcmrl_agent/meta/losses.py",
      "gq = agent.context_gq(m, ls, reconstruction_target(sets.mean(-2), all_transitions))",
      "gq = agent.context_gq(m, ls, reconstruction_target(sets.mean(-2)))",
      META_TESTS, "the context GQ-VAE's target is standardised with its own mode's set means, not every transition"),
    M("train-posterior-to-encoder", "dcmrl_agent/meta/train.py",
      'buffers.add(k, ep, to_encoder=(m == "prior"))', "buffers.add(k, ep, to_encoder=True)",
      BUFFER_TESTS, "posterior-mode episodes are also written to the encoder buffer"),
    M("buffers-keep-first", "dcmrl_agent/meta/buffers.py",
      "total -= kept.pop(0).shape[0]",
      "total -= kept.pop(-2).shape[0]",
      BUFFER_TESTS + ("tests/agent/test_fidelity.py",), "the encoder buffer keeps its first episodes instead of its last"),
    M("buffers-last-episode-only", "dcmrl_agent/meta/buffers.py",
      "        flat = self._flat[task]\n        if flat is None:\n            raise RuntimeError",
      "        flat = self.enc[task][-1] if self.enc[task] else None\n        if flat is None:\n            raise RuntimeError",
      BUFFER_TESTS, "encoder sets are drawn from the last episode only"),
    M("buffers-no-goal-forcing", "dcmrl_agent/meta/buffers.py",
      "if not (self.goal_forcing and len(self.reach[task]) > 0 and n > 1):", "if True:",
      ("tests/agent/test_fidelity.py",), "goal-transition forcing never puts a goal transition in the batch"),
    M("contrastive-negatives-from-anchor-tasks", "dcmrl_agent/meta/contrastive.py",
      "for t in rng.choice(outside, size=n_negatives, replace=True)", "for t in rng.choice(anchors, size=n_negatives, replace=True)",
      ("tests/agent/test_fidelity.py", "tests/agent/test_contrastive.py"), "the code sampler draws negatives from the anchors' own tasks"),
    M("contrastive-margin-sign", "dcmrl_agent/meta/contrastive.py",
      "loss = torch.clamp(margin - pos + neg, min=0.0)", "loss = torch.clamp(margin + pos - neg, min=0.0)",
      ("tests/agent/test_contrastive.py",), "the triplet loss pushes positives away and pulls negatives in"),
    M("train-posterior-context-mean", "dcmrl_agent/meta/train.py",
      "contexts[post] = rsample(cm, cls, gen)", "contexts[post] = cm",
      BUFFER_TESTS + ("tests/agent/test_golden.py",), "posterior-mode episodes act on the context's mean, not a sample of it"),
    M("encoder-features-order", "dcmrl_agent/meta/encoder.py",
      "column(reward), column(done)", "column(done), column(reward)",
      ("tests/agent/test_encoder.py",) + BUFFER_TESTS, "transition features put done before reward"),
    M("policy-not-residual", "dcmrl_agent/common/nets.py",
      "return prior_mean + d_mean, (prior_log_std + d_log_std).clamp(self.log_std_min, self.log_std_max)",
      "return d_mean, d_log_std.clamp(self.log_std_min, self.log_std_max)",
      META_TESTS + ("tests/agent/test_meta_train.py",), "the skill policy is not a residual on the skill prior"),
    # ------------------------------------------------------------------ GQ-VAE (meta/gqvae.py)
    M("gq-total-weights", "dcmrl_agent/meta/gqvae.py",
      '"total": commitment + self.mu * codebook + recon,', '"total": self.mu * commitment + codebook + recon,',
      GQ_TESTS, "mu weighs the commitment term instead of the codebook term"),
    M("gq-loss-weights-swapped", "dcmrl_agent/meta/gqvae.py",
      'return weight * (mu * losses["codebook"] + losses["reconstruction"]) + commitment_weight * losses["commitment"]',
      'return commitment_weight * (mu * losses["codebook"] + losses["reconstruction"]) + weight * losses["commitment"]',
      GQ_TESTS, "the GQ part weight and the commitment weight are swapped in meta-training's total"),
    M("gq-match-on-log-std", "dcmrl_agent/meta/gqvae.py",
      "return torch.cat([mean, log_std.exp()], dim=-1)", "return torch.cat([mean, log_std], dim=-1)",
      GQ_TESTS, "encoder outputs are matched on (mean, log_std) instead of (mean, scale)"),
    M("recon-target-no-sqrt-d", "dcmrl_agent/meta/gqvae.py",
      "return (x - flat.mean(0)) / (std * math.sqrt(x.shape[-1]))", "return (x - flat.mean(0)) / std",
      GQ_TESTS + ("tests/agent/test_meta_train.py::test_reconstruction_targets_are_standardised",),
      "the reconstruction target is not divided by sqrt(D)"),
    # ------------------------------------------------------------------ adaptation (adapt.py)
    M("adapt-buffer-with-conditioning", "dcmrl_agent/adapt.py",
      "for ep in cond if config.buffer_includes_conditioning else []:", "for ep in cond:",
      ADAPT_TESTS + ("tests/agent/test_fidelity.py",), "fine-tuning's replay buffer starts with the conditioning transitions (the code: empty)"),
    M("infer-last-episode", "dcmrl_agent/adapt.py",
      "feats = torch.cat([episode_features(e) for e in episodes if e.high_level_steps > 0])",
      "feats = torch.cat([episode_features(e) for e in episodes[-1:] if e.high_level_steps > 0])",
      ADAPT_TESTS, "the context is inferred from the last conditioning episode only"),
    M("infer-encoder-not-code", "dcmrl_agent/adapt.py",
      "_, _, mean, _ = agent.context_dist(feats[None].to(dev))", "mean, _, _, _ = agent.context_dist(feats[None].to(dev))",
      ADAPT_TESTS, "with executed context codes, the context is the encoder's mean, not its code's"),
    M("adapt-coef-sign", "dcmrl_agent/adapt.py",
      'gap = config.target_kl - out["kl"].mean()', 'gap = out["kl"].mean() - config.target_kl',
      ADAPT_TESTS, "the fine-tuning KL coefficient moves away from its target"),
    M("adapt-init-prior-coef", "dcmrl_agent/adapt.py",
      "float(agent.log_policy_post.detach().exp())", "float(agent.log_policy_prior.detach().exp())",
      ADAPT_TESTS, "fine-tuning starts from the prior-mode coefficient, not the posterior-mode one"),
    # ------------------------------------------------------------------ skills, collection, datasets
    M("chunks-cross-episodes", "dcmrl_agent/skills/data.py",
      "starts.append(offset + np.arange(len(act) - horizon + 1))", "starts.append(offset + np.arange(len(act) - horizon + 2))",
      SKILL_DATA_TESTS, "a skill chunk may run into the next episode"),
    M("chunks-obs-shifted", "dcmrl_agent/skills/data.py",
      "self.obs = np.concatenate([o[:-1] for o in episodes.observations]).astype(np.float32)",
      "self.obs = np.concatenate([o[1:] for o in episodes.observations]).astype(np.float32)",
      SKILL_DATA_TESTS, "chunk states are one step ahead of their actions"),
    M("collect-last-reward", "dcmrl_agent/common/collect.py",
      "skill_reward[i] += r", "skill_reward[i] = r",
      COLLECT_TESTS, "a skill's reward is its last step's, not the sum over its steps"),
    M("collect-truncation-terminates", "dcmrl_agent/common/collect.py",
      'rec["terminated"].append(float(bool(terminated)))', 'rec["terminated"].append(float(bool(terminated or truncated)))',
      COLLECT_TESTS, "time-limit truncation is stored as termination (no bootstrap)"),
    M("dataset-action-bound", "dcmrl_envs/datasets/common.py",
      "if t and np.abs(act).max() > 1.0:", "if t and np.abs(act).max() > 3.0:",
      ("tests/test_maze_dataset.py::test_check_catches_a_corrupted_dataset",), "the dataset check lets actions up to 3 through"),
    M("dataset-reward-check", "dcmrl_envs/datasets/common.py",
      "if np.any(episode.rewards != 0):", "if np.any(episode.rewards < 0):",
      ("tests/test_maze_dataset.py",), "the dataset check lets positive rewards through"),
    M("collect-latent-unclipped", "dcmrl_agent/common/collect.py",
      "z[idx] = np.clip(sample, -latent_bound, latent_bound)", "z[idx] = sample",
      COLLECT_TESTS, "sampled skills are not clipped to the latent bound"),
    # ------------------------------------------------------------------ envs
    M("maze-success-radius", "dcmrl_envs/maze/env.py",
      "success = dist <= self.success_radius", "success = dist <= 0.5 * self.success_radius",
      ("tests/test_maze_env.py",), "the maze's success disc has half the paper's radius"),
    M("maze-dense-reward", "dcmrl_envs/maze/env.py",
      "reward = math.exp(-dist)", "reward = math.exp(-2.0 * dist)",
      ("tests/test_maze_env.py",), "the dense reward decays twice as fast"),
    M("maze-action-frame", "dcmrl_envs/maze/env.py",
      "ctrl[1] = -min(max(a0, -1.0), 1.0)", "ctrl[1] = min(max(a0, -1.0), 1.0)",
      ("tests/test_maze_env.py",), "the row force pushes the wrong way in the simulator's frame"),
    M("maze-start-noise-one-sided", "dcmrl_envs/maze/env.py",
      "x, y = sx + rng.uniform(-START_NOISE, START_NOISE), sy + rng.uniform(-START_NOISE, START_NOISE)",
      "x, y = sx + rng.uniform(0.0, START_NOISE), sy + rng.uniform(0.0, START_NOISE)",
      ("tests/test_maze_env.py",), "the start noise only moves the agent up and right"),
    M("kitchen-threshold", "dcmrl_envs/kitchen/env.py",
      "if np.dot(diff, diff) >= BONUS_THRESH * BONUS_THRESH:", "if np.dot(diff, diff) >= 4 * BONUS_THRESH * BONUS_THRESH:",
      KITCHEN_CREDIT_TESTS, "a kitchen subtask counts as complete at twice FrankaKitchen's distance"),
    M("kitchen-terminates-early", "dcmrl_envs/kitchen/env.py",
      "terminated = self._n_credited == len(checks)", "terminated = self._n_credited >= len(checks) - 1",
      KITCHEN_CREDIT_TESTS, "the kitchen episode ends one subtask early"),
    # ------------------------------------------------------------------ report
    M("stats-aggregate-90", "dcmrl_agent/stats.py",
      ") -> dict[str, tuple[float, float, float]]:", ") -> dict[str, tuple[float, float, float]]:\n    confidence = 0.90",
      REPORT_TESTS, "the table's intervals (mean, median, IQM) are 90% ones"),
    M("stats-poi-swapped", "dcmrl_agent/stats.py",
      "return float(poi(a, b)), float(\"nan\"), float(\"nan\")", "return float(poi(b, a)), float(\"nan\"), float(\"nan\")",
      REPORT_TESTS, "P(X > Y) is computed as P(Y > X) when a method has one run per task"),
    M("stats-iqm-is-mean", "dcmrl_agent/stats.py",
      '"iqm": m.aggregate_iqm}', '"iqm": m.aggregate_mean}',
      REPORT_TESTS, "the IQM is the plain mean"),
    M("stats-window-off-by-one", "dcmrl_agent/stats.py",
      "lo = np.maximum(0, hi - window)", "lo = np.maximum(0, hi - window + 1)",
      REPORT_TESTS, "a run's score at episode K averages one episode fewer than the window"),
    M("stats-conditioning-counted", "dcmrl_agent/stats.py",
      "    keep = ~c\n", "    keep = np.ones_like(c)\n",
      REPORT_TESTS, "the conditioning episodes count in the score (the papers leave them out)"),
    M("report-curve-band-90", "dcmrl_agent/stats.py",
      "    def func(s: np.ndarray) -> np.ndarray:\n        with warnings.catch_warnings():",
      "    confidence = 0.9\n\n    def func(s: np.ndarray) -> np.ndarray:\n        with warnings.catch_warnings():",
      REPORT_TESTS, "the curves' shaded band is a 90% interval"),
    # ------------------------------------------------------------------ method registry
    M("registry-pearl-ft-unconditioned", "dcmrl_agent/methods.py",
      'MethodSpec("pearl-ft", "PEARL-ft", **_PEARL_FAMILY, conditioned=True,',
      'MethodSpec("pearl-ft", "PEARL-ft", **_PEARL_FAMILY, conditioned=False,',
      ("tests/test_stage_keys.py", "tests/agent/test_methods.py"),
      "PEARL-ft's trials lose their conditioning episodes (its stages and commands change)"),
    M("registry-rank-swapped", "dcmrl_agent/methods.py",
      'MethodSpec("dcmrl", "DCMRL", 0,', 'MethodSpec("dcmrl", "DCMRL", 2,',
      ("tests/agent/test_methods.py", *REPORT_TESTS), "the report orders DCMRL after SPiRL (and pairs it as Y)"),
    M("scoring-verdict-lenient", "dcmrl_agent/scoring.py",
      "    if low > 0.5:\n", "    if low > 0.4:\n",
      ("tests/agent/test_methods.py", *REPORT_TESTS, "tests/test_docs.py"), "a method is called better on an interval that reaches below 0.5"),
    # ------------------------------------------------------- issue 32: the fresh probe's five weak spots
    M("sac-learn-truncation-terminal", "dcmrl_agent/rl/sac.py",
      "buffer.add(obs, action, float(reward), next_obs, bool(terminated))",
      "buffer.add(obs, action, float(reward), next_obs, bool(terminated or truncated))",
      WEAK_SPOT_TESTS, "KL-SAC's learn() stores a time-limit truncation as terminal (no bootstrap at the time limit)"),
    M("maze-success-strict", "dcmrl_envs/maze/env.py",
      "success = dist <= self.success_radius", "success = dist < self.success_radius",
      WEAK_SPOT_TESTS, "the maze counts success only strictly inside the radius, not on it"),
    M("dataset-episode-seed-collide", "dcmrl_envs/datasets/common.py",
      "return np.random.default_rng([int(seed), int(index)])", "return np.random.default_rng(int(seed) + int(index))",
      WEAK_SPOT_TESTS, "per-episode dataset seeds collide across dataset seeds (seed + index)"),
    M("meta-target-lerp-swapped", "dcmrl_agent/meta/train.py",
      "polyak_update_(agent.critic_target, agent.critic, config.tau)",
      "polyak_update_(agent.critic, agent.critic_target, config.tau)",
      WEAK_SPOT_TESTS, "the meta target update has its arguments swapped: the critic moves toward the frozen target"),
    M("replay-never-newest", "dcmrl_agent/rl/replay.py",
      "idx = torch.randint(0, self.size, (batch_size,), generator=generator, device=gen_device).to(self.device)",
      "idx = torch.randint(0, max(self.size - 1, 1), (batch_size,), generator=generator, device=gen_device).to(self.device)",
      WEAK_SPOT_TESTS, "the replay buffer never samples its newest row"),
    # ------------------------------------------------- issue 32: shipped inputs, quiet stages, shipped skills
    M("stage-key-skips-shipped-skills", "benchmarks/stages.py",
      'extra["skills_sha256"] = digest(suite.skills)', 'pass  # the shipped skills are not part of the key',
      ("tests/test_stage_keys.py",), "a meta stage on shipped skills keeps its folder when the skills are re-exported"),
    M("stage-commands-not-quiet", "benchmarks/stages.py",
      '_set_env(QUIET_INTERRUPTS_ENV, "1")', "_set_env(QUIET_INTERRUPTS_ENV, None)",
      ("tests/test_runner_flags.py::test_ctrl_c_stops_the_runner_and_its_workers_with_one_line",),
      "on Ctrl-C every stage's command prints its own line beside the runner's"),
    M("shipped-skills-unchecked", "dcmrl_agent/meta/agent.py",
      '        if record.get("skills_sha256") and skills_digest(skills_dir) != record["skills_sha256"]:\n            raise CheckpointError(\n                f"the skills in',
      '        if False:\n            raise CheckpointError(\n                f"the skills in',
      ("tests/agent/test_provenance.py",), "a meta run whose recorded skills changed since is loaded anyway"),
]


# ------------------------------------------------------------------------------------------ running
def tracked_files(root: Path) -> list[str]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=root, capture_output=True, check=True)
    return [p for p in out.stdout.decode().split("\0") if p and (root / p).is_file()]


def copy_repo(root: Path, dest: Path) -> None:
    for rel in tracked_files(root):
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / rel, target)


def run_tests(python: str, copy: Path, tests: tuple[str, ...], timeout: float) -> tuple[str, float, str]:
    """``(outcome, seconds, last lines)``; outcome ``pass`` / ``fail`` / ``timeout`` / ``error``."""
    env = {**os.environ, "PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", "-p", "no:randomly", *tests]
    start = time.perf_counter()
    try:
        done = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - start, ""
    seconds = time.perf_counter() - start
    lines = (done.stdout + done.stderr).strip().splitlines()
    failed = [ln.split(" ", 1)[1].split(" - ")[0] for ln in lines if ln.startswith(("FAILED ", "ERROR "))]
    tail = failed[0] if failed else "\n".join(lines[-3:])
    if done.returncode == 0:
        return "pass", seconds, tail
    if done.returncode == 1:
        return "fail", seconds, tail
    if done.returncode == 2 and "error" in tail.lower():  # collection failed: the mutant broke an import
        return "fail", seconds, tail
    return "error", seconds, tail  # 3 internal error, 4 usage error, 5 no tests collected


def check_mutation(root: Path, m: Mutation) -> Optional[str]:
    path = root / m.file
    if not path.is_file():
        return f"file {m.file} not found"
    n = path.read_text().count(m.original)
    if n != 1:
        return f"original text found {n} times in {m.file} (must be exactly once): {m.original!r}"
    if m.original == m.replacement:
        return "replacement equals the original"
    return None


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", metavar="ID", help="run only these mutations")
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    parser.add_argument("--check", action="store_true", help="check that every mutation applies exactly once (no tests run)")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per test run (default 300; a timeout counts as caught)")
    parser.add_argument("--python", default=sys.executable, help="the interpreter that runs pytest (default: this one)")
    parser.add_argument("--skip-baseline", action="store_true", help="do not run the test selections unmutated first")
    args = parser.parse_args(argv)

    ids = [m.id for m in MUTATIONS]
    if len(set(ids)) != len(ids):
        print("duplicate mutation ids", file=sys.stderr)
        return 2
    chosen = MUTATIONS
    if args.only:
        unknown = sorted(set(args.only) - set(ids))
        if unknown:
            print(f"unknown mutation id(s): {', '.join(unknown)}; see --list", file=sys.stderr)
            return 2
        chosen = [m for m in MUTATIONS if m.id in args.only]
    if args.check:
        problems = [(m.id, p) for m in chosen if (p := check_mutation(ROOT, m)) is not None]
        for mid, problem in problems:
            print(f"{mid}: {problem}", file=sys.stderr)
        print(f"{len(chosen) - len(problems)} of {len(chosen)} mutations apply exactly once")
        return 1 if problems else 0
    if args.list:
        for m in chosen:
            note = f"  [survives: {m.why_survives}]" if m.why_survives else ""
            print(f"{m.id:32s} {m.file:36s} {m.description}{note}")
        return 0

    rows: list[tuple[Mutation, str, float, str]] = []  # mutation, status, seconds, detail
    with tempfile.TemporaryDirectory(prefix="dcmrl-mutate-") as tmp:
        copy = Path(tmp) / "repo"
        copy_repo(ROOT, copy)
        baseline: dict[tuple[str, ...], str] = {}
        if not args.skip_baseline:
            for tests in dict.fromkeys(m.tests for m in chosen):
                outcome, seconds, tail = run_tests(args.python, copy, tests, args.timeout)
                baseline[tests] = outcome
                mark = "ok" if outcome == "pass" else f"FAILS UNMUTATED ({outcome})"
                print(f"baseline {seconds:6.1f}s {mark}: {' '.join(tests)}", flush=True)
                if outcome != "pass" and tail:
                    print("    " + tail.replace("\n", "\n    "), flush=True)
        for m in chosen:
            problem = check_mutation(copy, m)
            if problem is None and baseline.get(m.tests, "pass") != "pass":
                problem = "its tests fail without the mutation"
            if problem is not None:
                rows.append((m, "ERROR", 0.0, problem))
                print(f"{m.id}: ERROR {problem}", flush=True)
                continue
            path = copy / m.file
            original = path.read_text()
            path.write_text(original.replace(m.original, m.replacement, 1))
            try:
                outcome, seconds, tail = run_tests(args.python, copy, m.tests, args.timeout)
            finally:
                path.write_text(original)
            status = {"fail": "caught", "timeout": "caught (timeout)", "pass": "survived"}.get(outcome, "ERROR")
            rows.append((m, status, seconds, tail if status != "survived" else ""))
            print(f"{m.id}: {status} ({seconds:.1f}s)", flush=True)

    # ---- the table
    print()
    print(f"| {'mutation':34s} | {'file':36s} | {'result':16s} | {'seconds':>7s} | first failing test |")
    print(f"| {'-' * 34} | {'-' * 36} | {'-' * 16} | {'-' * 7}:| --- |")
    for m, status, seconds, detail in rows:
        first = detail.splitlines()[0] if status.startswith("caught") and detail else ""
        print(f"| {m.id:34s} | {m.file:36s} | {status:16s} | {seconds:7.1f} | {first} |")
    caught = sum(s.startswith("caught") for _, s, _, _ in rows)
    survived = [m for m, s, _, _ in rows if s == "survived"]
    errors = [(m, d) for m, s, _, d in rows if s == "ERROR"]
    judged = caught + len(survived)
    share = caught / judged if judged else float("nan")
    print()
    print(f"caught {caught} of {judged} mutations ({share:.0%}); {len(errors)} error(s); total {sum(r[2] for r in rows):.0f} s of tests")
    for m in survived:
        print(f"  survived {m.id}: {m.description}")
        print(f"    why: {m.why_survives or 'UNEXPLAINED: write a test that catches it, or a why_survives note'}")
    for m, detail in errors:
        print(f"  error {m.id}: {detail}")
    unexplained = [m for m in survived if not m.why_survives]
    return 1 if errors or unexplained else 0


if __name__ == "__main__":
    sys.exit(main())
