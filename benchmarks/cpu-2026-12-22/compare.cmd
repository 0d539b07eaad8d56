/work/wt-docs/.venv/bin/python -m exojax.experiments.compare --config experiments/paper.toml --out /work/wt-docs/runs/compare --seeds 2
