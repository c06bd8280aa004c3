"""A sweep over the twin layer's gains as a heat map (matplotlib, from the DataFrame).

Run: python sweep_heatmap.py  (writes sweep-heatmap.png)
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import twinlayer as tl

df = tl.sweep(
    "paper",
    {"twin_control.gamma": [0.2, 0.4, 0.6, 0.8, 1.0], "twin_control.lambda": [0.5, 1.0, 2.0]},
    seeds=[1, 2],
)
print(df.columns.tolist()[:8], "…", len(df), "runs")

# Mean TL bound over the seeds at each point.
grid = df.groupby(["twin_control.lambda", "twin_control.gamma"])["tl_bound"].mean().unstack()
fig, ax = plt.subplots(figsize=(3.5, 2.4), dpi=150)
im = ax.imshow(grid.to_numpy(), origin="lower", aspect="auto", cmap="viridis")
ax.set_xticks(range(len(grid.columns)), [f"{g:g}" for g in grid.columns])
ax.set_yticks(range(len(grid.index)), [f"{l:g}" for l in grid.index])
ax.set_xlabel(r"$\gamma_t$")
ax.set_ylabel(r"$\lambda_t$")
fig.colorbar(im, ax=ax, label="TL bound")
fig.tight_layout()
fig.savefig("sweep-heatmap.png")
print(grid.round(4))
