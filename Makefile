# FG-EQA toolkit. `make dataset` and `make test` work on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
RUN ?= runs/default

.PHONY: venv dataset smoke test bench train eval export clean

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[test,ray]'
	$(BIN)/python -m pip install -q --no-deps rapidocr-onnxruntime==1.4.4   # see pyproject.toml
	$(BIN)/python -m pip install -q --no-deps openpi-client==0.1.2   # the tests' real client; it pins numpy<2
	touch $(STAMP)

venv: $(STAMP)

dataset: venv
	$(BIN)/fgeqa run manifests/default.yaml --out $(RUN)

smoke: venv
	$(BIN)/fgeqa run manifests/smoke.yaml --out runs/smoke

test: venv
	$(BIN)/python -m pytest -q -x -n 2 --dist loadfile --durations=15 tests   # two processes, a test file each

bench: venv
	$(BIN)/python -m bench

# The reference checkpoint (README, "Does the data teach?"): one call per stage. train/configs/reference.yaml
# states the whole stage-1 schedule, 4,000 steps at the peak rate, then 4,000, 2,000 and 2,000 more at half
# of it, each phase trained from the one before as --init would (12,000 in all; about 2 h on 2 cores; each
# phase's checkpoints under runs/train-stage1/phases/; a killed run continues with --resume), then stage 2.
train: venv
	$(BIN)/fgeqa train $(RUN)/manifest.json --stage 1 --config train/configs/reference.yaml --out runs/train-stage1
	$(BIN)/fgeqa train $(RUN)/manifest.json --stage 2 --init runs/train-stage1 --out runs/train-stage2

eval: venv
	$(BIN)/fgeqa eval $(RUN) --policy expert,stay,blind,random --policy compact-stage2=runs/train-stage2 --seeds 3 --out runs/eval-default

export: venv
	$(BIN)/fgeqa export lerobot $(RUN) runs/lerobot-default

clean:
	rm -rf $(VENV) runs
