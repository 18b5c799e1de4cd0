"""Gradient quality, memory and step time of the closed-loop tuning
(``vlwip_jax.tuning``), for ``docs/tuning.md``.

Parts (``--parts``, comma-separated), each written to ``OUT/<part>.json`` as
it finishes:

* ``gradients`` -- T5 (or ``--task noise``: T4, sigma 0.1-0.4) at the paper's gains, ``--seeds`` episodes (seeds
  1000.., heights 0.1-0.4 m cycled) per horizon in ``--horizons``: the
  per-episode gradients of the smooth loss w.r.t. the six log-gains (their
  mean is the batch gradient), their spread across seeds, and the batch
  gradient against central differences (``--fd-steps``) per gain; the same
  with truncated backprop (``--truncate`` segments of 0.1 s).
* ``simgap`` -- the sweeps' metrics of the untuned and the ``--tuned``
  controller (``--controller pd``: the paper's PD; ``mpc``: the current MPC)
  in the JAX simulator on the sweeps' seeds and levels (beside C MuJoCo's).
* ``mpc-gradients`` -- the MPC's per-episode gradients against central
  differences by horizon (:func:`mpc_gradients`).
* ``memory`` -- the compiled memory (``memory_analysis``) of the gradient of
  a ``--batch`` batch of ``--episode`` s episodes, checkpointed segments vs
  one segment (no inner remat), and peak RSS; the wall time of one such
  step after compilation (a tuning step).

    python benchmarks/tuning.py --out out/tuning-bench [--parts gradients,memory]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from vlwip_jax.model.params import VLWIPParams  # noqa: E402
from vlwip_jax.tuning import gains as gains_lib  # noqa: E402
from vlwip_jax.tuning.episode import EpisodeConfig, run_episode  # noqa: E402
from vlwip_jax.tuning.losses import episode_loss  # noqa: E402
from vlwip_jax.tuning.settings import TuneSettings  # noqa: E402
from vlwip_jax.tuning.tasks import make_batch, pd_factory  # noqa: E402

ROBOT = VLWIPParams()
S = TuneSettings()


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def _plan(args):
    if args.task != "noise":
        return None
    from vlwip_jax.experiments.sweeps import drive_plan
    return drive_plan(ROBOT, cache=(args.tuned or args.out) / "plan_t1.npz")


def _per_episode(config, task="terrain", plan=None):
    factory = pd_factory(task, ROBOT, plan, period=S.pd_period)

    def one(theta, d, steps=None):
        rec = run_episode(factory(gains_lib.gains_from(theta)), ROBOT, d, config, record_steps=steps)
        return episode_loss(task, rec, S.fall_weight), rec.fell
    return one


def gradients(args, out):
    """One compiled episode of the longest horizon; shorter horizons record
    only their first steps (``record_steps``)."""
    res = []
    names = gains_lib.GAIN_NAMES
    theta = gains_lib.zero_theta(jnp.float64)
    task, plan = args.task, _plan(args)
    levels = TuneSettings(task=task).resolved_levels()
    batch = make_batch(task, ROBOT, range(1000, 1000 + args.seeds), levels)
    longest = max(args.horizons)
    fns = {}
    for trunc in (None, args.truncate):
        one = _per_episode(EpisodeConfig(duration=longest, segment_steps=S.segment_steps,
                                         truncate_segments=trunc), task, plan)
        fns[trunc] = jax.jit(jax.vmap(jax.grad(lambda th, d, n, one=one: one(th, d, n)[0]),
                                      in_axes=(None, 0, None)))
        if trunc is None:
            fwd_all = jax.jit(jax.vmap(one, in_axes=(None, 0, None)))
    for horizon in args.horizons:
        n = jnp.asarray(int(round(horizon / S.pd_period)))
        for trunc in (None, args.truncate):
            t0 = time.perf_counter()
            per = jax.block_until_ready(fns[trunc](theta, batch, n))
            G = np.stack([np.asarray(per[k]) for k in names], 1)  # (B, 6)
            tg = time.perf_counter() - t0
            row = {"horizon_s": horizon, "truncate_s": None if trunc is None else trunc * S.segment_steps * S.dt,
                   "seeds": args.seeds, "grad_time_s": tg}
            mean = G.mean(0)
            row["batch_grad"] = dict(zip(names, mean.tolist()))
            row["batch_grad_norm"] = float(np.linalg.norm(mean))
            norms = np.linalg.norm(G, axis=1)
            row["episode_grad_norm_median"] = float(np.median(norms))
            row["episode_grad_norm_max"] = float(np.max(norms))
            row["episode_grad_std"] = dict(zip(names, G.std(0).tolist()))
            se = G.std(0) / np.sqrt(G.shape[0])
            row["rel_std_error"] = float(np.linalg.norm(se) / max(np.linalg.norm(mean), 1e-300))
            if trunc is None:
                fwd = lambda th: float(np.mean(fwd_all(th, batch, n)[0]))
                row["falls"] = int(np.sum(fwd_all(theta, batch, n)[1]))
                fd = {}
                for h in args.fd_steps:
                    fd[repr(h)] = {}
                    for k in names:
                        fd[repr(h)][k] = (fwd(dict(theta, **{k: theta[k] + h}))
                                          - fwd(dict(theta, **{k: theta[k] - h}))) / (2 * h)
                    v = np.array([fd[repr(h)][k] for k in names])
                    fd[repr(h)]["rel_error"] = float(np.linalg.norm(mean - v) / max(np.linalg.norm(v), 1e-300))
                    fd[repr(h)]["cosine"] = float(mean @ v / max(np.linalg.norm(mean) * np.linalg.norm(v), 1e-300))
                row["central_differences"] = fd
            else:
                full = next(r for r in res if r["horizon_s"] == horizon and r["truncate_s"] is None)
                g_full = np.array([full["batch_grad"][k] for k in names])
                row["cosine_to_full"] = float(mean @ g_full / max(np.linalg.norm(mean) * np.linalg.norm(g_full), 1e-300))
                for h in args.fd_steps:
                    fdv = np.array([full["central_differences"][repr(h)][k] for k in names])
                    row[f"cosine_to_fd_{h!r}"] = float(mean @ fdv / max(np.linalg.norm(mean) * np.linalg.norm(fdv), 1e-300))
            res.append(row)
            _log(json.dumps(row))
            name = "gradients.json" if task == "terrain" else f"gradients-{task}.json"
            (out / name).write_text(json.dumps(res, indent=2) + "\n")


def memory_mpc(args, out):
    """``memory`` for ``--controller mpc``: the tuning's own batch gradient
    (``loss_and_grad``: per-episode clip, 0.1 s checkpointed segments) of
    ``--batch`` MPC episodes of ``--episode`` s on ``--task``; compiled memory,
    one step's wall time, peak RSS (no one-segment variant: its compile alone
    would take hours)."""
    from vlwip_jax.tuning.objective import loss_and_grad, training_batch
    from vlwip_jax.tuning.parameters import tunable

    settings = TuneSettings.for_task(args.task, controller="mpc", train_seeds=args.batch,
                                     episode=args.episode).validate()
    batch = training_batch(settings, ROBOT)
    theta = tunable("mpc", args.task).zero(jnp.float64)
    t0 = time.perf_counter()
    compiled = jax.jit(loss_and_grad(settings, ROBOT, None)).lower(theta, batch).compile()
    ma = compiled.memory_analysis()
    row = {"controller": "mpc", "task": args.task, "batch": args.batch,
           "episode_s": args.episode, "segment_steps": settings.segment_steps,
           "compile_s": time.perf_counter() - t0}
    for k in ("temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes",
              "generated_code_size_in_bytes"):
        row[k] = int(getattr(ma, k, -1))
    _log(f"mpc checkpointed: {row}")
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(theta, batch))
        times.append(time.perf_counter() - t0)
    row["step_s"] = times
    row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    _log(f"mpc checkpointed: {row}")
    (out / "memory-mpc.json").write_text(json.dumps(row, indent=2) + "\n")


def mpc_gradients(args, out):
    """The ``--task`` MPC's per-episode gradients (current weights, first plan
    held) at each of ``--horizons``: ``--seeds`` training episodes (seeds
    1000.., the task's levels cycled), one compiled episode of the longest
    horizon read at the shorter ones (``record_steps``). Per episode: the
    gradient against central differences (``--fd-steps[0]``); across seeds:
    the batch mean's norm, the episodes' median and largest norms, the
    relative standard error of the mean, and the batch mean against central
    differences of the batch loss (the tuning's own gradient)."""
    from vlwip_jax.tuning.losses import episode_loss
    from vlwip_jax.tuning.objective import training_batch
    from vlwip_jax.tuning.parameters import tunable
    from vlwip_jax.tuning.tasks import mpc_factory

    horizon = max(args.horizons)
    settings = TuneSettings.for_task(args.task, controller="mpc", train_seeds=args.seeds,
                                     episode=horizon).validate()
    batch = training_batch(settings, ROBOT)
    param = tunable("mpc", args.task)
    factory = mpc_factory(args.task, ROBOT, period=settings.mpc_period)
    first = factory(param.reference)
    cfg = EpisodeConfig(duration=horizon, segment_steps=settings.segment_steps)

    def loss(theta, d, n):
        mpc = factory(param.values(theta, settings.log_bound))
        ctrl = mpc._replace(init=first.init)  # the first plan held (the gradient leaves it out)
        rec = run_episode(ctrl, ROBOT, d, cfg, record_steps=n)
        return episode_loss(args.task, rec, settings.fall_weight,
                            speed_weight=settings.speed_weight), rec.fell

    # per episode: vmap of the episode's gradient (not jacrev of the batch,
    # which would run every episode's reverse pass once per episode)
    grads = jax.jit(jax.vmap(jax.grad(lambda th, d, n: loss(th, d, n)[0]),
                             in_axes=(None, 0, None)))
    f = jax.jit(jax.vmap(loss, in_axes=(None, 0, None)))
    theta, h = param.zero(jnp.float64), args.fd_steps[0]
    res = {"task": args.task, "seeds": args.seeds, "fd_step": h, "weights": list(param.names),
           "horizons": {}}
    for T in sorted(args.horizons):
        t0 = time.perf_counter()
        n = jnp.asarray(int(round(T / settings.mpc_period)), jnp.int32)
        G = jax.block_until_ready(grads(theta, batch, n))
        ad = np.stack([np.asarray(G[k]) for k in param.names], 1)  # (B, weights)
        t_grad = time.perf_counter() - t0
        fd = np.stack([(np.asarray(f(dict(theta, **{k: theta[k] + h}), batch, n)[0])
                        - np.asarray(f(dict(theta, **{k: theta[k] - h}), batch, n)[0])) / (2 * h)
                       for k in param.names], 1)
        nf = np.linalg.norm(fd, axis=1)
        na = np.linalg.norm(ad, axis=1)
        mean, fd_mean = ad.mean(0), fd.mean(0)
        se = ad.std(0) / np.sqrt(ad.shape[0])
        res["horizons"][repr(T)] = {
            "falls": int(np.sum(np.asarray(f(theta, batch, n)[1]))),
            "ad": ad.tolist(), "fd": fd.tolist(),
            "grad_norm": na.tolist(),
            "rel_error": (np.linalg.norm(ad - fd, axis=1) / nf).tolist(),
            "cosine": (np.sum(ad * fd, 1) / (na * nf)).tolist(),
            "batch_grad_norm": float(np.linalg.norm(mean)),
            "episode_grad_norm_median": float(np.median(na)),
            "episode_grad_norm_max": float(np.max(na)),
            "rel_std_error": float(np.linalg.norm(se) / max(np.linalg.norm(mean), 1e-300)),
            "batch_rel_error": float(np.linalg.norm(mean - fd_mean)
                                     / max(np.linalg.norm(fd_mean), 1e-300)),
            "batch_cosine": float(mean @ fd_mean / max(np.linalg.norm(mean)
                                                       * np.linalg.norm(fd_mean), 1e-300)),
            "grad_time_s": t_grad}
        _log(f"mpc gradients {T} s: {res['horizons'][repr(T)]}")
        (out / f"mpc-gradients-{args.task}.json").write_text(json.dumps(res, indent=2) + "\n")


def memory(args, out):
    if args.controller == "mpc":
        return memory_mpc(args, out)
    batch = make_batch("terrain", ROBOT, range(1000, 1000 + args.batch), S.resolved_levels())
    theta = gains_lib.zero_theta(jnp.float64)
    res = {"batch": args.batch, "episode_s": args.episode, "dt": S.dt}
    variants = [("checkpointed", S.segment_steps, args.episode),
                ("one_segment", int(round(args.episode / S.dt)), args.episode)]
    variants += [(f"checkpointed_{h:g}s", S.segment_steps, h) for h in args.memory_horizons]
    for label, seg, horizon in variants:
        one = _per_episode(EpisodeConfig(duration=horizon, segment_steps=seg))
        f = jax.value_and_grad(lambda th: jnp.mean(jax.vmap(one, in_axes=(None, 0))(th, batch)[0]))
        t0 = time.perf_counter()
        compiled = jax.jit(f).lower(theta).compile()
        ma = compiled.memory_analysis()
        row = {"segment_steps": seg, "episode_s": horizon, "compile_s": time.perf_counter() - t0}
        for k in ("temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes",
                  "generated_code_size_in_bytes"):
            row[k] = int(getattr(ma, k, -1))
        if label == "checkpointed":
            compiled(theta)[0].block_until_ready()
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(compiled(theta))
                times.append(time.perf_counter() - t0)
            row["step_s"] = times
        row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        res[label] = row
        _log(f"{label}: {row}")
        (out / "memory.json").write_text(json.dumps(res, indent=2) + "\n")


def simgap(args, out):
    """The sweeps' metrics in the JAX simulator on the sweeps' own seeds
    (0..trials-1) and levels, for the untuned and the tuned controller."""
    from vlwip_jax.tasks import NoiseSweep, PDGains, TerrainSweep
    from vlwip_jax.tuning.controllers import read_tuned_gains, read_tuned_weights
    from vlwip_jax.tuning.losses import batch_metrics
    from vlwip_jax.tuning.parameters import tunable
    from vlwip_jax.tuning.tasks import mpc_factory

    task = args.task
    plan = None
    if task == "noise" and args.controller == "pd":
        from vlwip_jax.experiments.sweeps import drive_plan
        plan = drive_plan(ROBOT, cache=Path(args.tuned) / "plan_t1.npz")
    levels = TerrainSweep().heights if task == "terrain" else NoiseSweep().sigmas
    if args.controller == "pd":
        factory = pd_factory(task, ROBOT, plan, period=S.pd_period)
        pairs = (("pd", PDGains()), ("pd-tuned", read_tuned_gains(args.tuned, task)))
        segment = S.segment_steps
    else:
        factory = mpc_factory(task, ROBOT, period=S.mpc_period)
        pairs = (("mpc", tunable("mpc", task).reference),
                 ("mpc-tuned", read_tuned_weights(args.tuned, task)))
        segment = 10
    cfg = EpisodeConfig(duration=args.episode, segment_steps=segment)
    metric = "mean_abs_thetad" if task == "terrain" else "final_error"
    res = {"task": task, "controller": args.controller, "episode_s": args.episode,
           "trials": args.trials, "results": {}}
    for name, gains in pairs:
        run = jax.jit(lambda d, g=gains: jax.vmap(lambda e: run_episode(factory(g), ROBOT, e, cfg))(d))
        res["results"][name] = {}
        for level in levels:
            batch = make_batch(task, ROBOT, range(args.trials), [level])
            rec = run(batch)
            m = batch_metrics(task, rec)
            res["results"][name][repr(float(level))] = {
                metric: float(np.mean(m[metric])), "std": float(np.std(m[metric])),
                "falls": int(np.sum(m["fell"])), "fallbacks": int(np.sum(np.asarray(rec.fallbacks))),
                "fell_seeds": np.nonzero(m["fell"])[0].tolist()}
            _log(f"{name} {level}: {res['results'][name][repr(float(level))]}")
        suffix = "" if args.controller == "pd" else f"-{args.controller}"
        (out / f"simgap-{task}{suffix}.json").write_text(json.dumps(res, indent=2) + "\n")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/tuning-bench"))
    p.add_argument("--parts", default="gradients,memory")
    p.add_argument("--horizons", type=lambda s: [float(v) for v in s.split(",")], default=[0.5, 1, 2, 5])
    p.add_argument("--seeds", type=int, default=16)
    p.add_argument("--fd-steps", type=lambda s: [float(v) for v in s.split(",")], default=[1e-3, 3e-2])
    p.add_argument("--truncate", type=int, default=3, help="truncation window in 0.1 s segments")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--episode", type=float, default=5.0)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--memory-horizons", type=lambda s: [float(v) for v in s.split(",") if v],
                   default=[1.0], help="memory: further checkpointed horizons [s] (compile only)")
    p.add_argument("--task", default="terrain", help="gradients, simgap: terrain or noise")
    p.add_argument("--tuned", type=Path, default=None, help="simgap: a tuning's output folder")
    p.add_argument("--controller", default="pd", choices=("pd", "mpc"),
                   help="simgap: the controller tuned in --tuned")
    p.add_argument("--trials", type=int, default=20, help="simgap: seeds 0..trials-1")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for part in args.parts.split(","):
        {"gradients": gradients, "memory": memory, "simgap": simgap,
         "mpc-gradients": mpc_gradients}[part](args, args.out)


if __name__ == "__main__":
    main()
