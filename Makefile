# zsnav: thin front end over CMake and the staged world pipeline.
# Every real rule lives in CMake (build) or in `zsnav` (stages).
BUILD ?= build
JOBS  ?= 2
ZSNAV := $(BUILD)/bin/zsnav
PROFILE ?= default
FAMILY  ?= thor
SEED    ?= 1
WORLD   ?= worlds/$(FAMILY)-$(PROFILE)-s$(SEED)
# A failing command before `| tail` fails its recipe.
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c

.PHONY: table2 table3 table4 table5 supp2 supp3 paper-table pretrain-gt uoi-buffers-gt report fuzz deps build bin test test-unit check smoke demo world world-plan perception pretrain bench clean golden-update asan lint format

deps:
	@bash scripts/deps.sh

# The compiler's output goes to $(BUILD)/build.log; its tail is shown on failure.
# `build` makes every target (tests, benchmarks, the Python module); the
# pipeline's targets need only the zsnav binary (`bin`).
build bin: deps
	@cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release $(CMAKE_ARGS) >/dev/null
	@cmake --build $(BUILD) -j$(JOBS) $(if $(filter bin,$@),--target zsnav) >$(BUILD)/build.log 2>&1 \
	  || { tail -n 60 $(BUILD)/build.log; exit 1; }
	@echo "[build] $(BUILD)/bin/zsnav (log: $(BUILD)/build.log)"

test: build
	cd $(BUILD) && ctest --output-on-failure -j$(JOBS)

# The unit tests and every finite-difference gradient check (seconds).
test-unit: build
	cd $(BUILD) && ctest --output-on-failure -j$(JOBS) -L 'unit|gradcheck'

check: test-unit

smoke: build
	cd $(BUILD) && ctest --output-on-failure -L e2e

# The staged world: `zsnav plan` writes one make target per scene and stage,
# so `make -j2 world` builds independent scenes in parallel and resumes.
# SKIP_BUILD=1: use the binary as it is (tests that run make while others run).
world-plan: $(if $(SKIP_BUILD),,bin)
	@$(ZSNAV) plan --family $(FAMILY) --profile $(PROFILE) --seed $(SEED) --out $(WORLD)

# Each stage in turn over all its scenes (make -j over the scenes), with
# one progress line per stage (zsnav tally) instead of a line per scene.
WORLD_STAGES      := scenes render graph episodes
PERCEPTION_STAGES := backbone features detector buffers
run-stage = $(MAKE) --no-print-directory -f $(WORLD)/world.mk -j$(JOBS) STAGE_FLAGS=--brief stage-$(1) \
	| $(ZSNAV) tally --world $(WORLD) --stage $(1)

world: world-plan
	@$(foreach s,$(WORLD_STAGES),$(call run-stage,$(s)) &&) true

perception: world
	@$(foreach s,$(PERCEPTION_STAGES),$(call run-stage,$(s)) &&) true

# The unlabeled-object pretraining (issue 28): known-class crops, the TFG, its images of unlabeled classes, the UOI.
PRETRAIN_STAGES := crops tfg tfg-generate uoi uoi-buffers
pretrain: perception
	@$(foreach s,$(PRETRAIN_STAGES),$(call run-stage,$(s)) &&) true
# The same f_t with the ground-truth CLS, in uoi_buffers_gt/ (supplementary Table 2).
pretrain-gt: pretrain
	@$(MAKE) --no-print-directory uoi-buffers-gt
uoi-buffers-gt:
	@$(MAKE) --no-print-directory -f $(WORLD)/world.mk -j$(JOBS) STAGE_FLAGS=--brief stage-uoi-buffers-gt \
	  | $(ZSNAV) tally --world $(WORLD) --stage uoi-buffers-gt

# The main job: world, perception, the unlabeled-object pretraining, the
# Baseline and LWMCM trained with the profile's budget (each resumes if
# interrupted), each one's best checkpoint on val, then test once.
CKPT  ?= $(WORLD)/baseline.h5
PAPER_TABLE = $(if $(filter robothor,$(FAMILY)),table3,table2)
LWMCM ?= $(WORLD)/lwmcm.h5
demo: pretrain
	@$(ZSNAV) train --world $(WORLD) --model baseline --out $(CKPT) --quiet --restart-stale
	@$(ZSNAV) select --world $(WORLD) --checkpoints $(CKPT) --out $(WORLD)/select_baseline.json | tail -1
	@$(ZSNAV) train --world $(WORLD) --model lwmcm --out $(LWMCM) --quiet --restart-stale
	@$(ZSNAV) select --world $(WORLD) --checkpoints $(LWMCM) --out $(WORLD)/select_lwmcm.json | tail -1
	@echo
	@$(ZSNAV) evaluate --world $(WORLD) --agent random --split test --seeds 3 --out $(WORLD)/eval_random_test.json
	@$(ZSNAV) evaluate --world $(WORLD) --agent baseline --checkpoint $(CKPT).best.h5 --split test --seeds 1 \
	  --out $(WORLD)/eval_baseline_test.json | tail -n +3
	@$(ZSNAV) evaluate --world $(WORLD) --agent lwmcm --checkpoint $(LWMCM).best.h5 --split test --seeds 1 \
	  --out $(WORLD)/eval_lwmcm_test.json | tail -n +3
	@$(ZSNAV) evaluate --world $(WORLD) --agent oracle --split test --seeds 1 --out $(WORLD)/eval_oracle_test.json \
	  | tail -n +3
	@echo
	@echo "Beside the paper's $(PAPER_TABLE) (one training seed here; make $(PAPER_TABLE) for three and every agent):"
	@mkdir -p $(WORLD)/tables
	@$(ZSNAV) table --name $(PAPER_TABLE) --row Random=$(WORLD)/eval_random_test.json \
	  --row Baseline=$(WORLD)/eval_baseline_test.json --row LWMCM=$(WORLD)/eval_lwmcm_test.json --out $(WORLD)/tables/demo
	@echo
	@echo "files: $(WORLD)/ (world, perception, pretraining), $(CKPT) and $(LWMCM) with their .best.h5," \
	  "curves (.curves.png), $(WORLD)/eval_*_test.json"

# The paper's tables: Tables 2 (thor) and 3 (robothor) of Random and every
# agent, Table 4 (each LWMCM component added in turn), Table 5 (its losses
# and meta-learning removed one at a time), supplementary Table 2 (LWMCM's
# checkpoints evaluated again with the ground-truth CLS), supplementary
# Table 3 (L ≥ 5).
# Each row is trained with TABLE_SEEDS at the profile's budget, selected on
# val and evaluated once on test; `zsnav table` writes
# $(WORLD)/tables/NAME.md and .json (mean ± std over seeds, a 95% bootstrap
# interval over episodes, the paper's numbers beside). Resumable: a row's
# evaluation that exists is not redone (remove $(WORLD)/runs/ to redo).
TABLE_SEEDS  ?= 1 2 3
TRAIN_FLAGS  ?=# e.g. --steps 60000 for a quick look (the tables' test)
# What runs before any training: the world's stages (checking them takes a
# minute at tiny even when all is up to date; TABLE_PREREQ= skips that).
TABLE_PREREQ ?= pretrain
RUNS          = $(WORLD)/runs
# A row: its model, its train settings (`zsnav train --config`), its label.
row_baseline     := baseline|{}|Baseline
row_sp           := sp|{}|SP
row_savn         := savn|{}|SAVN
row_gman         := gman|{}|GMAN
row_lwmcm        := lwmcm|{}|LWMCM
row_uot          := baseline|{"targets": "known+unknown"}|+UOT
row_tfg_uoi      := lwmcm|{"net": {"mcfm": false, "mogl": false}}|+TFG+UOI
row_mcfm         := lwmcm|{"net": {"mogl": false}}|+MCFM
row_no_lmcfm     := lwmcm|{"net": {"l_mcfm": false}}|No L_mcfm
row_no_lcca      := lwmcm|{"net": {"l_cca": false}}|No L_cca
row_no_meta_mcfm := lwmcm|{"net": {"meta_mcfm": false}}|MCFM no meta
row_no_meta_mogl := lwmcm|{"net": {"meta_mogl": false}}|MOGL no meta
row_lwmcm_gt     := lwmcm|{}|LWMCM (UOI GT)
table2_rows := baseline sp savn gman lwmcm
table3_rows := baseline sp savn gman lwmcm
table4_rows := baseline uot tfg_uoi mcfm lwmcm
table5_rows := no_lmcfm no_lcca no_meta_mcfm no_meta_mogl lwmcm
supp2_rows  := lwmcm lwmcm_gt
supp3_rows  := lwmcm
table2_random := 1
table3_random := 1
supp3_buckets := 1 5
row-field = $(word $(2),$(subst |, ,$(subst $(space),@,$(row_$(1)))))
row-model = $(call row-field,$(1),1)
row-config = $(subst @, ,$(call row-field,$(1),2))
row-label = $(subst @, ,$(call row-field,$(1),3))
empty :=
space := $(empty) $(empty)
comma := ,
define row_seed_rule
$(RUNS)/$(1)_s$(2).test.json: | $(TABLE_PREREQ)
	@mkdir -p $(RUNS)
	@echo '$(call row-config,$(1))' > $(RUNS)/$(1).config.json
	@$(ZSNAV) train --world $(WORLD) --model $(call row-model,$(1)) --config $(RUNS)/$(1).config.json --seed $(2) \
	  --out $(RUNS)/$(1)_s$(2).h5 --quiet --restart-stale $(TRAIN_FLAGS) > /dev/null
	@$(ZSNAV) select --world $(WORLD) --checkpoints $(RUNS)/$(1)_s$(2).h5 --out $(RUNS)/$(1)_s$(2).select.json > /dev/null
	@$(ZSNAV) evaluate --world $(WORLD) --agent $(call row-model,$(1)) --checkpoint $(RUNS)/$(1)_s$(2).h5.best.h5 \
	  --split test --seeds 1 --out $$@ > /dev/null
	@echo "[table] $(1) seed $(2): $$@"
endef
$(foreach r,baseline sp savn gman lwmcm uot tfg_uoi mcfm no_lmcfm no_lcca no_meta_mcfm no_meta_mogl,\
  $(foreach s,$(TABLE_SEEDS),$(eval $(call row_seed_rule,$(r),$(s)))))
# The LWMCM rows' checkpoints, evaluated with the ground-truth CLS.
define gt_seed_rule
$(RUNS)/lwmcm_gt_s$(1).test.json: $(RUNS)/lwmcm_s$(1).test.json | $(TABLE_PREREQ) uoi-buffers-gt
	@$(ZSNAV) evaluate --world $(WORLD) --agent lwmcm --checkpoint $(RUNS)/lwmcm_s$(1).h5.best.h5 --split test \
	  --seeds 1 --uoi-cls ground_truth --out $$@ > /dev/null
	@echo "[table] lwmcm (UOI GT) seed $(1): $$@"
endef
$(foreach s,$(TABLE_SEEDS),$(eval $(call gt_seed_rule,$(s))))
$(RUNS)/random.test.json: | $(TABLE_PREREQ)
	@mkdir -p $(RUNS)
	@$(ZSNAV) evaluate --world $(WORLD) --agent random --split test --seeds 3 --out $@ > /dev/null
TABLE_FILES = $(if $($(TABLE)_random),$(RUNS)/random.test.json) \
  $(foreach r,$($(TABLE)_rows),$(foreach s,$(TABLE_SEEDS),$(RUNS)/$(r)_s$(s).test.json))
table-rows  = $(if $($(TABLE)_random),--row Random=$(RUNS)/random.test.json) \
  $(foreach r,$($(TABLE)_rows),--row '$(call row-label,$(r))=$(subst $(space),$(comma),$(strip \
    $(foreach s,$(TABLE_SEEDS),$(RUNS)/$(r)_s$(s).test.json)))')
paper-table: $(TABLE_FILES)
	@mkdir -p $(WORLD)/tables
	@$(ZSNAV) table --name $(TABLE) $(table-rows) --buckets $(or $($(TABLE)_buckets),1) --out $(WORLD)/tables/$(TABLE) \
	  --curves $(WORLD)/tables/$(TABLE)_curves.png
table2 table4 table5 supp2 supp3:
	@$(MAKE) --no-print-directory paper-table FAMILY=thor TABLE=$@
table3:
	@$(MAKE) --no-print-directory paper-table FAMILY=robothor TABLE=table3

# The report: WORLD/report/README.md, the paper's claims checked on the
# tables made, the tables, the figures (Fig. 7 from the Baseline's and
# LWMCM's seed-1 runs on the same test episodes), the artifacts, the times.
# REPORT_TABLES: the tables it makes first (resumable); empty: what exists.
REPORT_TABLES ?= $(if $(filter robothor,$(FAMILY)),table3,table2 table4 table5 supp2 supp3)
report: $(REPORT_TABLES)
	@if [ -f $(RUNS)/baseline_s1.h5.best.h5 ] && [ -f $(RUNS)/lwmcm_s1.h5.best.h5 ]; then \
	  for a in baseline lwmcm; do [ -f $(RUNS)/$$a.trajectories.json ] || $(ZSNAV) evaluate --world $(WORLD) \
	    --agent $$a --checkpoint $(RUNS)/$${a}_s1.h5.best.h5 --split test --seeds 1 \
	    --trajectories $(RUNS)/$$a.trajectories.json > /dev/null || exit 1; done; \
	  traj="--trajectories $(RUNS)/baseline.trajectories.json $(RUNS)/lwmcm.trajectories.json"; fi; \
	$(ZSNAV) report --world $(WORLD) $$traj
	@echo "report: $(WORLD)/report/README.md"

bench: bin
	$(ZSNAV) bench render --family thor --size 300
	$(ZSNAV) bench env
	$(ZSNAV) bench nn
	$(ZSNAV) bench train --model baseline --profile paper

golden-update: build
	ZSNAV_GOLDEN_UPDATE=1 $(BUILD)/bin/render_renderer_test --gtest_filter='*Golden*'
	git status --short tests/golden

# Every test under ASan + UBSan (a UB report fails its test); -O2, since the
# e2e tests' trainings at -O0 would take hours on 2 cores; -g1: line tables
# are all the reports need, and without variable tracking a unit compiles
# in 0.53-0.76 of the time (-g).
asan: deps
	cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O2 -g1 -DNDEBUG" \
	  -DZSNAV_PYTHON=OFF -DZSNAV_SANITIZE_ADDRESS=ON -DZSNAV_SANITIZE_UNDEFINED=ON >/dev/null
	cmake --build build-asan -j$(JOBS) && cd build-asan && LSAN_OPTIONS=suppressions=$(CURDIR)/tests/lsan.supp \
	  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 ctest --output-on-failure -j$(JOBS)

# libFuzzer targets (clang, ASan + UBSan) of the settings and catalog JSON,
# the AI2-THOR import and the HDF5 readers, FUZZ_SECONDS each; a crash
# leaves its input in build-fuzz/fuzz/ (make it a regression test).
FUZZ_SECONDS ?= 600
FUZZ_TARGETS ?= config ai2thor h5
fuzz: deps
	@command -v clang++ >/dev/null || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq clang >/dev/null; }
	@cmake -S . -B build-fuzz -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
	  -DZSNAV_FUZZ=ON -DZSNAV_BUILD_TESTS=OFF -DZSNAV_PYTHON=OFF >/dev/null
	@cmake --build build-fuzz -j$(JOBS) --target zsnav $(addprefix fuzz_,$(FUZZ_TARGETS)) >build-fuzz/build.log 2>&1 \
	  || { tail -n 40 build-fuzz/build.log; exit 1; }
	@bash scripts/fuzz_corpus.sh build-fuzz
	@for t in $(FUZZ_TARGETS); do echo "[fuzz] $$t for $(FUZZ_SECONDS) s"; \
	  (cd build-fuzz/fuzz && ZSNAV_FUZZ_AI2THOR=$(CURDIR)/build-fuzz/fuzz/template ASAN_OPTIONS=detect_leaks=0 \
	    ../bin/fuzz_$$t -max_total_time=$(FUZZ_SECONDS) -timeout=30 -rss_limit_mb=4096 -print_final_stats=1 \
	    corpus_$$t seeds_$$t > $$t.log 2>&1) || { tail -n 40 build-fuzz/fuzz/$$t.log; exit 1; }; \
	  grep -E "stat::number_of_executed_units|Done" build-fuzz/fuzz/$$t.log | tail -2; done

lint:
	clang-format --dry-run --Werror $$(git ls-files '*.h' '*.cc')

format:
	clang-format -i $$(git ls-files '*.h' '*.cc')

clean:
	rm -rf $(BUILD) build-asan
