# %% [markdown]
# # Two runs side by side, from Python
#
# A notebook in plain Python (the `# %%` cells open as a notebook in VS Code, or with
# jupytext). It needs the `pandas` extra: `pip install "walkassist[pandas]"`.
# Make two recordings first:
#
#     walkassist run --scenario paper-flat-10 -o runs/flat10.mcap
#     walkassist run --scenario paper-flat-16 -o runs/flat16.mcap
#
# and run it as a script: `python docs/examples/compare_runs.py runs/flat10.mcap
# runs/flat16.mcap` (it writes `compare_runs.png` next to the first recording).

# %%
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # a file, not a window: drop this line in a notebook
import matplotlib.pyplot as plt

from walkassist.recording.reader import load_run

first, second = (Path(p) for p in (sys.argv[1:3] if len(sys.argv) > 2 else
                                   ("runs/flat10.mcap", "runs/flat16.mcap")))

# %% [markdown]
# ## Load a run
# `load_run` reads the MCAP file; `to_pandas(component)` gives one DataFrame per
# component, indexed by simulation time `t` [s], one column per variable.

# %%
run_a, run_b = load_run(first), load_run(second)
walker_a = run_a.to_pandas("walker")
walker_b = run_b.to_pandas("walker")
print(run_a.scenario, walker_a.shape, "speed unit:", run_a.unit("walker.v"))
print(walker_a[["x", "y", "v"]].describe().loc[["mean", "max"]])

# %% [markdown]
# ## Plot a variable, compare two runs
# The heading speed `v` [m/s] of both runs, and the braking gain the controller asked
# for.

# %%
fig, (ax_v, ax_k) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for run, walker in ((run_a, walker_a), (run_b, walker_b)):
    ax_v.plot(walker.index, walker["v"], label=run.scenario or run.path)
    ax_k.plot(walker.index, walker["K_r"], label=run.scenario or run.path)
ax_v.set_ylabel(f"v [{run_a.unit('walker.v')}]")
ax_k.set_ylabel(f"K_r [{run_a.unit('walker.K_r')}]")
ax_k.set_xlabel("t [s]")
ax_v.legend()
out = first.with_name("compare_runs.png")
fig.savefig(out, dpi=80)
print("figure:", out)

# %% [markdown]
# ## One number per run
# Time to the end, mean speed and energy braked away: a stronger user (16 N) arrives
# sooner and the walker brakes more.

# %%
for run, walker in ((run_a, walker_a), (run_b, walker_b)):
    print(f"{run.scenario}: end {walker.index[-1]:.2f} s, mean v {walker['v'].mean():.3f} m/s, "
          f"braked {walker['E_dissipated'].iloc[-1]:.1f} J")
