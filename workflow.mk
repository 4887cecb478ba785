# The paper's workflow, as file targets (one writer per file):
#   photos -> contours -> fits -> PB design -> 12 planters -> 12 DEM runs -> effects -> BBD design -> 17 planters
#   -> 17 DEM runs -> response models -> desirability optimum -> verification run (+ conventional, S1-S4) -> report.
# Variables: PRESET (test|default|paper), SEED, THREADS (per DEM run), LAUNCH (prefix for DEM recipes, e.g.
# LAUNCH="srun -N1 -n1 -c8"), B (build folder; the preset and seed are part of its default name).
# Never end a variable line with a comment: the spaces before '#' become part of the value.

PRESET ?= default
SEED ?= 0
THREADS ?= 1
LAUNCH ?=
B ?= build/$(PRESET)-s$(SEED)
MODEL_Y1 ?= quadratic
MODEL_Y2 ?= linear
MESH_FLAGS ?=
# a penetration the stability watch stops is run again at half the step this many times (dem-run --retry-unstable)
RETRY_UNSTABLE ?= 1
DEM := $(LAUNCH) $(BIN)/dem-run

USER_PHOTOS := $(wildcard data/beaks/*.png)
ifeq ($(USER_PHOTOS),)
BEAKS := S1 S2 S3 S4
PHOTO_DIR := $(B)/photos
else
BEAKS := $(patsubst data/beaks/%.png,%,$(USER_PHOTOS))
PHOTO_DIR := data/beaks
endif
FITS := $(BEAKS:%=$(B)/fit/%.json)
CASES := conventional $(BEAKS) optimum

all: $(B)/report.md
	@$(BIN)/python workflow/report.py headline $(B)/verify.json

# -- the run lists are made from the design tables, then make restarts with them ------------------------------
ifeq (,$(filter clean distclean venv test test-slow test-cluster lint warm,$(MAKECMDGOALS)))
include $(B)/pb/runs.mk
ifdef PB_RUNS
include $(B)/bbd/runs.mk
endif
endif
PB_RUNS ?=
BBD_RUNS ?=

# -- stage 1: photos, contours, fits (Table 1) -----------------------------------------------------------------
$(B)/photos/%.png $(B)/photos/%.truth.json: | $(STAMP)
	@mkdir -p $(@D)
	$(BIN)/beakfit synth --curve $* --seed $(SEED) -o $(B)/photos/$*.png --truth $(B)/photos/$*.truth.json

$(B)/contour/%.csv $(B)/contour/%.png: $(PHOTO_DIR)/%.png | $(STAMP)
	@mkdir -p $(@D)
	$(BIN)/beakfit contour $< -o $(B)/contour/$*.csv --overlay $(B)/contour/$*.png

$(B)/fit/%.json $(B)/fit/%.png: $(B)/contour/%.csv
	@mkdir -p $(@D)
	$(BIN)/beakfit fit $< --seed $(SEED) -o $(B)/fit/$*.json --plot $(B)/fit/$*.png

# -- stage 2: Plackett-Burman screening (Tables 2, 4, 5; Fig. 7) ------------------------------------------------
$(B)/pb/factors.toml: $(FITS)
	@mkdir -p $(@D)
	$(BIN)/doe levels $^ -o $@

$(B)/pb/design.csv: $(B)/pb/factors.toml
	$(BIN)/doe pb $< -o $@

$(B)/pb/runs.mk: $(B)/pb/design.csv
	$(BIN)/doe ids $< --make-var PB_RUNS -o $@

$(B)/pb/run/%/planter.stl: $(B)/pb/design.csv
	@mkdir -p $(@D)
	$(BIN)/planter-mesh --design $< --run $* $(MESH_FLAGS) -o $@

$(B)/pb/results.csv: $(B)/pb/design.csv $(PB_RUNS:%=$(B)/pb/run/%/metrics.json)
	$(BIN)/doe collect $^ -o $@

$(B)/pb/effects.json $(B)/pb/effects.png &: $(B)/pb/results.csv
	$(BIN)/doe effects $< -o $(B)/pb/effects.json --pareto $(B)/pb/effects.png

# -- stage 3: Box-Behnken response surfaces (Tables 6-8, eqs. 3-4, Figs. 8-9) -------------------------------------
$(B)/bbd/factors.toml: $(B)/pb/effects.json
	@mkdir -p $(@D)
	$(BIN)/doe select $< --top 3 -o $@

$(B)/bbd/design.csv: $(B)/bbd/factors.toml
	$(BIN)/doe bbd $< --center 5 -o $@

$(B)/bbd/runs.mk: $(B)/bbd/design.csv
	$(BIN)/doe ids $< --make-var BBD_RUNS -o $@

$(B)/bbd/run/%/planter.stl: $(B)/bbd/design.csv
	@mkdir -p $(@D)
	$(BIN)/planter-mesh --design $< --run $* $(MESH_FLAGS) -o $@

$(B)/bbd/results.csv: $(B)/bbd/design.csv $(BBD_RUNS:%=$(B)/bbd/run/%/metrics.json)
	$(BIN)/doe collect $^ -o $@

$(B)/bbd/model_Y1.json $(B)/bbd/anova_Y1.md &: $(B)/bbd/results.csv
	$(BIN)/doe fit $< --response Y1 --model $(MODEL_Y1) --allow-constant -o $(B)/bbd/model_Y1.json --report $(B)/bbd/anova_Y1.md \
	  --plots $(B)/bbd/plots_Y1

$(B)/bbd/model_Y2.json $(B)/bbd/anova_Y2.md &: $(B)/bbd/results.csv
	$(BIN)/doe fit $< --response Y2 --model $(MODEL_Y2) --allow-constant -o $(B)/bbd/model_Y2.json --report $(B)/bbd/anova_Y2.md \
	  --plots $(B)/bbd/plots_Y2

# -- stage 4: optimum, verification and the comparison planters (Table 9, Figs. 10-11) ----------------------------
$(B)/optimum.json: $(B)/bbd/model_Y1.json $(B)/bbd/model_Y2.json
	$(BIN)/optimize $^ --goal Y1=min --goal Y2=min -o $@

$(B)/front.csv $(B)/front.png &: $(B)/bbd/model_Y1.json $(B)/bbd/model_Y2.json
	$(BIN)/optimize pareto $^ -o $(B)/front.csv --plot $(B)/front.png

$(B)/compare/conventional/planter.stl: | $(STAMP)
	@mkdir -p $(@D)
	$(BIN)/planter-mesh --conventional $(MESH_FLAGS) -o $@

$(B)/compare/optimum/planter.stl: $(B)/optimum.json
	@mkdir -p $(@D)
	$(BIN)/planter-mesh $< $(MESH_FLAGS) -o $@

$(B)/compare/%/planter.stl: $(B)/fit/%.json
	@mkdir -p $(@D)
	$(BIN)/planter-mesh $< $(MESH_FLAGS) -o $@

$(B)/verify.json: $(B)/optimum.json $(B)/compare/optimum/metrics.json $(B)/compare/conventional/metrics.json
	$(BIN)/optimize verify $(B)/optimum.json $(B)/compare/optimum/metrics.json \
	  --reference $(B)/compare/conventional/metrics.json -o $@

# -- DEM: one shared bed, then one penetration run per planter ----------------------------------------------------
$(B)/.warm: | $(STAMP)
	@mkdir -p $(@D)
	$(BIN)/dem-run warm
	@touch $@

$(B)/bed.h5: | $(B)/.warm
	$(DEM) bed $(PRESET) --seed $(SEED) --threads $(THREADS) -o $@

%/run.h5: %/planter.stl $(B)/bed.h5 | $(B)/.warm
	$(DEM) penetrate $(B)/bed.h5 $< --run-id $(notdir $*) --seed $(SEED) --threads $(THREADS) \
	  --retry-unstable $(RETRY_UNSTABLE) -o $@

%/metrics.json %/force_depth.csv: %/run.h5
	$(BIN)/dem-run metrics $< -o $*/metrics.json --csv $*/force_depth.csv

# -- stage 5: the report -------------------------------------------------------------------------------------------
REPORT_INPUTS := $(FITS) $(B)/pb/factors.toml $(B)/pb/results.csv $(B)/pb/effects.json $(B)/pb/effects.png \
  $(B)/bbd/results.csv $(B)/bbd/model_Y1.json $(B)/bbd/model_Y2.json $(B)/optimum.json $(B)/front.csv \
  $(B)/verify.json $(CASES:%=$(B)/compare/%/metrics.json) $(B)/bed.h5

$(B)/report.md: $(REPORT_INPUTS)
	$(BIN)/python workflow/report.py build $(B) --preset $(PRESET) --seed $(SEED) -o $@

warm: | $(STAMP)
	$(BIN)/dem-run warm

# -- optional: is the optimum better than the conventional planter beyond the replicate noise? ---------------------
# (not part of 'all': REPLICATES more planter offsets of each comparison planter, one run at a time)
REPLICATES ?= 4
comma := ,
empty :=
space := $(empty) $(empty)
replicates: $(B)/report.md
	$(BIN)/python benchmarks/workflow_replicates.py $(B) --seeds $(REPLICATES) --base-seed $(SEED) --cases $(subst $(space),$(comma),$(CASES))

.PHONY: warm replicates
