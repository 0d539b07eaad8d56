/work/wt-docs/.venv/bin/python -m exojax tune --config experiments/paper.toml --out /work/wt-docs/runs/paper --backend auto
