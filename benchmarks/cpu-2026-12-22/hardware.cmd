/work/wt-docs/.venv/bin/python -m exojax tune --config experiments/hardware.toml --out /work/wt-docs/runs/hardware --backend auto
