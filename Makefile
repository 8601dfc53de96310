# dhcal — `make calibrate` runs the whole method of the paper on a session; `make help` lists
# the verbs. One pattern rule per artefact (pipelines/calibrate.mk), each with the stage binary
# that makes it among its prerequisites, so changing a stage re-runs exactly what depends on it
# and a second `make calibrate` does nothing. Artefacts go under $(OUT)/<session>/.

.DELETE_ON_ERROR:
.SUFFIXES:
.SECONDEXPANSION:
# No bare .SECONDARY: (it made every file intermediate, so a deleted artefact was never remade):
# pipelines/artefacts.mk names every file of the graph instead, so make keeps and remakes each.
MAKEFLAGS += --no-builtin-rules

## SESSION: `demo` (the embedded demo, simulated from pipelines/demo/) or a session folder
## holding session.json.
SESSION ?= demo
## OUT: where artefacts go.
OUT ?= out
CARGO ?= cargo
BIN ?= target/release
## FIT_FLAGS: extra flags for every dhcal-fit run (objective, --free, --fix, bounds).
FIT_FLAGS ?=

# make names files by words: a space in SESSION or OUT would split every path that holds it.
ifneq ($(words $(SESSION)) $(words $(OUT)),1 1)
$(error SESSION='$(SESSION)' OUT='$(OUT)': make cannot name files in a path with a space (or an empty one); move or link the session to a path without spaces)
endif

.DEFAULT_GOAL := help

include pipelines/build.mk
include pipelines/session.mk
# The session's plan (recordings, fits, raw files), generated from session.json; only the
# verbs that run the pipeline need it, so `make help` or `make build` never simulate.
ifneq ($(filter-out help build test bench clean,$(or $(MAKECMDGOALS),help)),)
include $(O)/plan.mk
endif
# A static-pose session (session.json of schema dhcal.pose-session/1: a URDF and a table of
# measured poses) has a pipeline of its own; a recorded one (Vicon + encoders) the calibration
# table's. (Before plan.mk exists SESSION_KIND is empty: make then remakes plan.mk and starts again.)
ifeq ($(SESSION_KIND),poses)
include pipelines/poses.mk
else
include pipelines/calibrate.mk
endif
include pipelines/render.mk
include pipelines/artefacts.mk

.PHONY: help build test bench plan calibrate setpoints render clean

help: ## This list.
	@echo "dhcal make verbs:"
	@grep -hE '^[a-z][a-z-]*:.*## ' $(MAKEFILE_LIST) | sed -E 's/^([a-z-]+):.*## /  make \1\t/' | expand -t 22
	@echo "variables: SESSION=$(SESSION) (demo | a folder with session.json), OUT=$(OUT), FIT_FLAGS='$(FIT_FLAGS)'"
	@echo "one artefact alone: make $(OUT)/demo/fit-all/fit.json (see pipelines/calibrate.mk)"

build: ## Build every stage binary (release).
	$(CARGO) build --release --workspace --bins

test: build ## Unit tests and the end-to-end tests (which run make on small simulated sessions).
	$(CARGO) test --workspace --release

bench: build ## Benchmarks: 1 GB Nexus CSV ingest (MB/s, peak RSS), then the fit against the scipy peer.
	bash pipelines/bench/ingest.sh
	bash pipelines/bench/run.sh

plan: $(O)/plan.mk ## Simulate the demo (SESSION=demo) and write the session's plan.mk: what `make -n` needs first.

calibrate: $(O)/report.md ## Run the whole pipeline on SESSION; writes $(OUT)/<session>/report.md and report.html.

render: $(O)/report.png ## Render report.html in headless Chromium (apt-get install chromium) to $(OUT)/<session>/report.png.
setpoints: ## Closed loop: each run's joint setpoints from its model (what the arm executes for verification).

clean: ## Remove $(OUT) (never cargo's target/).
	rm -rf $(OUT)
