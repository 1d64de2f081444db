# cdsim: every target creates or reuses its own virtual environment in .venv
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test lint test-pythons quick shape-study front front2000 scatter reproduce reproduce-pentagons reproduce-disks bench bench-accuracy bench-compaction bench-skip bench-threads stress stress-io clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

## make demo: install, run the small disk sample end to end, analyse it, draw the figures
demo: $(STAMP)
	$(BIN)/cdsim run configs/small/demo.yaml -o runs/demo.h5 --force
	$(BIN)/cdsim analyze runs/demo.h5 -o runs/demo-analysis --force
	$(BIN)/cdsim figures runs/demo.h5 -o runs/demo-figures --force
	@echo "demo done: runs/demo.h5, runs/demo-analysis/curves.csv, runs/demo-figures/"

## make test: lint, format check, then the test suite on two processes (pytest-xdist; a
## test file's tests stay in one process, so its module fixtures are built once)
test: $(STAMP)
	$(BIN)/ruff check cdsim tests scripts
	$(BIN)/ruff format --check cdsim tests scripts
	$(BIN)/pytest -n 2 --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check cdsim tests scripts
	$(BIN)/ruff format --check cdsim tests scripts

## make test-pythons: the test suite on the other interpreters pyproject.toml declares
## (pyenv's, one virtual environment each in .venv/pyX.Y)
PYTHONS ?= 3.10 3.12 3.13
test-pythons:
	@for v in $(PYTHONS); do \
	  py=$$(ls -d $$(pyenv root 2>/dev/null)/versions/$$v.*/bin/python 2>/dev/null | tail -n 1); \
	  if [ -z "$$py" ]; then echo "python $$v: not installed (pyenv install $$v)"; exit 1; fi; \
	  echo "== $$py"; \
	  $$py -m venv $(VENV)/py$$v && $(VENV)/py$$v/bin/pip install -q -e '.[dev]' \
	    && $(VENV)/py$$v/bin/pytest -q -p no:cacheprovider || exit 1; \
	done

## make quick: the small variants of S1 and S2, then their analysis and figures
quick: $(STAMP)
	$(BIN)/cdsim run configs/small/disks.yaml -o runs/small-disks.h5 --force
	$(BIN)/cdsim run configs/small/pentagons.yaml -o runs/small-pentagons.h5 --force
	$(BIN)/cdsim analyze runs/small-disks.h5 --force
	$(BIN)/cdsim analyze runs/small-pentagons.h5 --force
	$(BIN)/cdsim figures runs/small-pentagons.h5 runs/small-disks.h5 -o runs/small-figures --force

## make reproduce: S1 and S2 at full size (hours), both at once (one core each), then
## analysis and figures; resumable (run it again after an interruption)
reproduce: $(STAMP)
	mkdir -p runs
	$(MAKE) -j2 --no-print-directory reproduce-pentagons reproduce-disks
	$(BIN)/cdsim analyze runs/pentagons.h5 --force
	$(BIN)/cdsim analyze runs/disks.h5 --force
	$(BIN)/cdsim figures runs/pentagons.h5 runs/disks.h5 -o runs/figures --force

# one sample: a new run, or --resume of an interrupted one; progress in runs/NAME.log
reproduce-pentagons reproduce-disks: reproduce-%: $(STAMP)
	@echo "configs/$*.yaml -> runs/$*.h5 (progress: tail -f runs/$*.log)"
	@if [ -f runs/$*.h5 ]; then $(BIN)/cdsim run configs/$*.yaml --resume >> runs/$*.log 2>&1; \
	else $(BIN)/cdsim run configs/$*.yaml > runs/$*.log 2>&1; fi \
	|| { tail -n 5 runs/$*.log; exit 1; }

## make shape-study: the shape study's ensembles (docs/shape-study.md; 400 to 4000 grains, and the
## configs' compaction at full size), as sweeps on a LocalCluster (one worker per core);
## resumable: run it again to continue
SHAPE_SWEEPS := shape-seeds-pentagons shape-seeds-disks shape-prep-mu0-pentagons-compaction \
	shape-prep-mu0-pentagons shape-prep-mu0-disks-compaction shape-prep-mu0-disks \
	shape-knobs-pentagons shape-knobs2-pentagons shape-size-pentagons shape-size-disks \
	shape-knobs-2000-pentagons shape-contact-2000-pentagons shape-alert-2000-pentagons \
	shape-size-4000-pentagons shape-size-4000-disks shape-compaction-pentagons shape-compaction-disks \
	shape-compaction-full-disks shape-compaction-full-pentagons shape-compaction-4000-pentagons \
	shape-compaction-rule-pentagons shape-compaction-rule-disks
shape-study: $(STAMP)
	for s in $(SHAPE_SWEEPS); do $(BIN)/cdsim sweep configs/sweeps/$$s.yaml --analyze || exit 1; done

## make front: run time against error by ensembles of perturbed twins, after the
## shape study's seed sweeps (their packings are the twins' start); BENCHMARKS.md
front: $(STAMP)
	$(BIN)/cdsim sweep configs/sweeps/shape-seeds-pentagons.yaml
	$(BIN)/cdsim sweep configs/sweeps/shape-seeds-disks.yaml
	$(BIN)/cdsim sweep configs/sweeps/front-pentagons.yaml --analyze --eq-from 0.2
	$(BIN)/cdsim sweep configs/sweeps/front-disks.yaml --analyze --eq-from 0.2
	$(BIN)/cdsim sweep configs/sweeps/front-pentagons-more.yaml --analyze --eq-from 0.2
	$(BIN)/cdsim sweep configs/sweeps/front-disks-more.yaml --analyze --eq-from 0.2
	$(BIN)/python -m scripts.study.front runs/sweeps/front-pentagons+runs/sweeps/front-pentagons-more \
		runs/sweeps/front-disks+runs/sweeps/front-disks-more --figure docs/images/front.png

## make front2000: the front at 2000 grains: twins of one 2000-grain packing per shape at the
## configs' solve and at the tighter reference (BENCHMARKS.md, "The front at 2000 grains");
## CPU minutes a twin: S1 about 30 (configs) and 96 (reference), S2 about 4 and 78;
## resumable: run it again
front2000: $(STAMP)
	for s in pentagons disks; do \
		$(BIN)/cdsim sweep configs/sweeps/front2000-compaction-$$s.yaml --workers 1 || exit 1; \
		for v in configs tight; do $(BIN)/cdsim sweep configs/sweeps/front2000-$$s-$$v.yaml \
			--workers 1 --analyze --eq-from 0.2 || exit 1; done; done
	$(BIN)/python -m scripts.study.scatter runs/sweeps/front2000-pentagons-configs \
		runs/sweeps/front2000-pentagons-tight runs/sweeps/front2000-disks-configs \
		runs/sweeps/front2000-disks-tight --markdown --members-out docs/data/front2000/members.csv

## make scatter: why twins of one packing scatter, one engine choice switched per setting
## (BENCHMARKS.md, "Why twins scatter"); resumable: run it again to continue
SCATTER_SWEEPS := scatter-pentagons scatter-pentagons-switches scatter-disks \
	scatter-pentagons-more scatter-pentagons-recovery scatter-pentagons-recovery-more \
	scatter-pentagons-rest scatter-pentagons-configs scatter-disks-configs \
	scatter-pentagons-configs-more scatter-pentagons-solver scatter-pentagons-solver-more scatter-pentagons-tight
SCATTER_S1 := runs/sweeps/scatter-pentagons+runs/sweeps/scatter-pentagons-more+runs/sweeps/scatter-pentagons-switches+runs/sweeps/scatter-pentagons-recovery+runs/sweeps/scatter-pentagons-recovery-more+runs/sweeps/scatter-pentagons-rest
scatter: $(STAMP)
	@mkdir -p runs/scatter
	for s in pentagons disks; do f=runs/scatter/compacted-$$s.h5; \
		if [ -f $$f ]; then r=--resume; else r=; fi; \
		$(BIN)/cdsim run configs/sweeps/bases/$$s-compaction.yaml -o $$f $$r --quiet || exit 1; done
	for s in $(SCATTER_SWEEPS); do $(BIN)/cdsim sweep configs/sweeps/$$s.yaml --workers 1 --analyze --eq-from 0.2 || exit 1; done
	$(BIN)/python -m scripts.study.scatter $(SCATTER_S1) runs/sweeps/scatter-disks \
		runs/sweeps/scatter-pentagons-configs+runs/sweeps/scatter-pentagons-configs-more+runs/sweeps/scatter-pentagons-solver+runs/sweeps/scatter-pentagons-solver-more+runs/sweeps/scatter-pentagons-tight \
		runs/sweeps/scatter-disks-configs --markdown \
		--members-out docs/data/scatter/members.csv

bench: $(STAMP)
	$(BIN)/python -m scripts.bench.engine

bench-skip: $(STAMP)
	$(BIN)/python -m scripts.bench.skip

bench-threads: $(STAMP)
	$(BIN)/python -m scripts.bench.threads

bench-compaction: $(STAMP)
	$(BIN)/python -m scripts.bench.compaction

bench-accuracy: $(STAMP)
	$(BIN)/python -m scripts.study.accuracy

stress: $(STAMP)
	$(BIN)/python -m scripts.stress.stability

## make stress-io: full disks, kills, signals, torn files ... -> bench-results/stress_io.md
stress-io: $(STAMP)
	$(BIN)/python -m scripts.stress.io

clean:
	rm -rf $(VENV) runs *.egg-info
