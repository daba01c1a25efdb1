# SafflowerPick: `make demo` and `make test` each set everything up from a clean clone.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= $(MUJOCO_GL)

.PHONY: setup syslibs demo test test-slow lint format bench results results-eval results-bench weights stage-model pick-model pick-data data agent agent-seed1 agent-harvest ship-agents clean gallery calibrate-weights
SAFFLOWER := $(VENV)/bin/safflower
MODELS := pointnet pointnet2 pointnet2_msg pointsafnet
# Epochs and wall-time caps of the shipped runs (PointSafNet on one core; the others in turn on the other).
EPOCHS_pointsafnet ?= 30
MINUTES_pointsafnet ?= 110
EPOCHS_pointnet ?= 6
MINUTES_pointnet ?= 16
EPOCHS_pointnet2 ?= 6
MINUTES_pointnet2 ?= 28
EPOCHS_pointnet2_msg ?= 6
MINUTES_pointnet2_msg ?= 34
EPOCHS_pointnet2_xyz ?= 5
MINUTES_pointnet2_xyz ?= 26
EPOCHS_pointsafnet_xyz ?= 15
MINUTES_pointsafnet_xyz ?= 62

# System libraries: Open3D needs libusb-1.0-0; headless MuJoCo rendering needs EGL (libegl1, Mesa's drivers).
SYSLIBS := libusb-1.0-0 libegl1 libgl1 libgl1-mesa-dri
# The slow tests also open the 3-D viewer (`safflower view`) in a real headless browser.
SLOW_SYSLIBS := chromium
syslibs:
	@missing=""; for p in $(SYSLIBS) $(EXTRA_SYSLIBS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "Installing system libraries:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	  else \
	    echo "Missing system libraries:$$missing"; \
	    echo "Install them with: sudo apt-get install$$missing"; exit 1; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	@test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

setup: syslibs $(STAMP)

demo: setup
	$(VENV)/bin/safflower demo --force  # demo_out is make demo's own folder: a rerun replaces it

test: setup
	$(PY) -m pytest -q -m "not slow" --timeout=900

test-slow: setup
	@$(MAKE) --no-print-directory syslibs EXTRA_SYSLIBS="$(SLOW_SYSLIBS)"
	$(PY) -m pip install -q -e '.[dev,rllib]'  # the RLlib backend's runtime libraries (tests/test_rllib.py)
	$(PY) -m pytest -q -m slow --timeout=3600

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# The factors of the one-factor-at-a-time shifted sets (data/factor_*; defined before `data`, whose
# prerequisites expand when it is read).
SHIFT_FACTORS := none variety palette light response camera
# Data for the shipped weights and the README tables (plants of one split never appear in another; the
# held-out test sets come from a seed not used for training).
data: setup data/seg_train/meta.json data/heldout_realistic/meta.json data/heldout_off/meta.json \
	data/heldout7001_realistic/meta.json data/heldout7001_off/meta.json \
	data/heldout_fused3_realistic/meta.json data/heldout_fused3_off/meta.json \
	data/shifted_realistic/meta.json data/heldout_dense/meta.json data/heldout_surface/meta.json \
	data/shifted_primitives/meta.json data/shifted_raycast/meta.json data/shifted_overcast/meta.json \
	$(foreach f,$(SHIFT_FACTORS),data/factor_$(f)/meta.json)
# Training data for transfer: the five training varieties mixed, randomised palettes, lights and camera
# response, and mixed captures (single view, fused rig, dense photogrammetry-like, whole-surface samples).
data/seg_train/meta.json:
	$(SAFFLOWER) dataset --out data/seg_train --plants 720 --views 3 --seed 1000 --noise realistic --split all \
	  --preset mixed --lighting randomised --response randomised --capture mixed --workers 2
data/heldout_%/meta.json:
	$(SAFFLOWER) dataset --out data/heldout_$* --plants 40 --seed 7000 --noise $* --split test
# A second, larger picking held-out set: 400 plants of a seed never used for tuning (about 1400 heads).
data/heldout7001_%/meta.json:
	$(SAFFLOWER) dataset --out data/heldout7001_$* --plants 400 --seed 7001 --noise $* --split test
# The paper's capture: three cameras around the plant fused into one cloud (40 plants, seed 7002).
data/heldout_fused3_%/meta.json:
	$(SAFFLOWER) dataset --out data/heldout_fused3_$* --plants 40 --seed 7002 --noise $* --split test --cameras 3
# The shifted domain (cross-domain protocol; never used for training or tuning): the held-out variety
# tall_spineless, the held-out glaucous palette, a low warm sun, a shifted camera response, and another
# camera (848 x 480, 70 degree HFOV, 0.6-1.2 m), single view, realistic depth noise.
data/shifted_realistic/meta.json:
	$(SAFFLOWER) dataset --out data/shifted_realistic --plants 40 --seed 7100 --noise realistic --split test \
	  --preset tall_spineless --appearance glaucous --lighting low_sun --response shifted \
	  --width 848 --height 480 --hfov 70 --distance 0.6 1.2
# A second shifted set, defined after the training ranges were last changed and never looked at before the
# final evaluation: fresh random cultivars, the glaucous palette, an overcast sky brighter and flatter than any
# training light, the shifted camera response, and a close-range camera (1280 x 720, 0.35-0.5 m).
data/shifted_overcast/meta.json:
	$(SAFFLOWER) dataset --out data/shifted_overcast --plants 40 --seed 7500 --noise realistic --split test \
	  --preset randomised --appearance glaucous --lighting overcast --response shifted \
	  --width 1280 --height 720 --distance 0.35 0.5
# The shifted domain one factor at a time (diagnosis, never training or tuning): 20 potted plants of seed 7400
# each, with only that factor of data/shifted_realistic changed ("none": the in-domain settings; the factor
# settings FACTOR_* are below).
FACTOR_none :=
FACTOR_variety := --preset tall_spineless
FACTOR_palette := --appearance glaucous
FACTOR_light := --lighting low_sun
FACTOR_response := --response shifted
FACTOR_camera := --width 848 --height 480 --hfov 70 --distance 0.6 1.2
data/factor_%/meta.json:
	$(SAFFLOWER) dataset --out data/factor_$* --plants 20 --seed 7400 --noise realistic --split test $(FACTOR_$*)
# Dense all-round clouds: a photogrammetry-like fused capture of 12 views, and whole-surface samples.
data/heldout_dense/meta.json:
	$(SAFFLOWER) dataset --out data/heldout_dense --plants 20 --seed 7200 --noise off --split test --capture dense
data/heldout_surface/meta.json:
	$(SAFFLOWER) dataset --out data/heldout_surface --plants 20 --seed 7201 --noise off --split test --capture surface
# A second shifted source with other modelling (perception.data.synthetic_plant: cylinder stems, flat elliptic
# leaves, sphere fruit balls, a point tuft; with each head's picking point), seen by one noisy depth camera
# (Open3D hidden-point removal).
data/shifted_primitives/meta.json:
	rm -rf data/shifted_primitives  # an older copy without the heads' truth
	$(PY) -c "from perception.data import write_synthetic_dataset as w; w('data/shifted_primitives', {'test': 40}, seed=7300, num_points=60000, view=True)"
# A second sensing path: random cultivars of the training ranges ray-cast by Open3D (no MuJoCo renderer).
data/shifted_raycast/meta.json:
	$(PY) bench/raycast_source.py --out data/shifted_raycast --plants 40 --seed 7600 --force

# Shipped weights: each model trained with the project's own command on data/seg_train (`make -j2 weights`
# trains two at a time, one torch thread each: `make weights-pointsafnet & make weights-pointnet2
# weights-pointnet2_msg weights-xyz weights-pointnet` is how the shipped ones were run). Checkpoints are
# selected on the validation split.
weights: $(addprefix weights-,$(MODELS)) weights-xyz weights-pointsafnet-xyz stage-model
# The decayed-tuft stage model (perception.stage): logistic weights on the training split, threshold on val.
stage-model: setup data/seg_train/meta.json
	$(PY) -m safflower_cli.stage --data data/seg_train --out assets/weights/stage.json --force
# The learned per-head picking correction (perception.pick_model): ridge on the rule's residuals, fitted on two
# training sets of its own (random cultivars, the potted plants), no test seed.
PICK_TRAIN_R := --noise realistic --split train --preset randomised --appearance randomised --lighting randomised --response randomised
# The MLP (perception.fit_pick_model): random cultivars, seeds 44000, 46000, 47000 and 49000 (800 plants each;
# 46000, 47000 and 49000 used nowhere else), and potted plants, seed 45000; a seed ensemble of 5 point nets
# (MlpConfig.members), fitted on the rule with the dense-cloud thinning (PickingConfig.thin_voxel_m: 34 of the
# 3200 training clouds are thinned). The earlier ridge model was fitted on the first 400 plants' set
# (data/pick_train_cultivars) and seed 45000: `... fit_pick_model --kind ridge`.
PICK_TRAIN_SETS := data/pick_train_cultivars800 data/pick_train_cultivars_b data/pick_train_cultivars_c data/pick_train_cultivars_d data/pick_train_potted
pick-data: setup
	test -f data/pick_train_cultivars800/meta.json || $(SAFFLOWER) dataset --out data/pick_train_cultivars800 --plants 800 --seed 44000 $(PICK_TRAIN_R)
	test -f data/pick_train_cultivars_b/meta.json || $(SAFFLOWER) dataset --out data/pick_train_cultivars_b --plants 800 --seed 46000 $(PICK_TRAIN_R)
	test -f data/pick_train_cultivars_c/meta.json || $(SAFFLOWER) dataset --out data/pick_train_cultivars_c --plants 800 --seed 47000 $(PICK_TRAIN_R)
	test -f data/pick_train_cultivars_d/meta.json || $(SAFFLOWER) dataset --out data/pick_train_cultivars_d --plants 800 --seed 49000 $(PICK_TRAIN_R)
	test -f data/pick_train_potted/meta.json || $(SAFFLOWER) dataset --out data/pick_train_potted --plants 200 --seed 45000 --noise realistic --split train
pick-model: pick-data
	$(PY) -m safflower_cli.fit_pick_model --data $(PICK_TRAIN_SETS) --out assets/weights/pick_model.json --force
# PointSafNet's fine-tuning set: the segmentation training split plus the random-cultivar sets above (3200
# single views of 3200 training-range plants; links, no copies), validated on data/seg_train's val split.
SEG_TRAIN_PLUS := data/seg_train data/pick_train_cultivars800 data/pick_train_cultivars_b data/pick_train_cultivars_c data/pick_train_cultivars_d
data/seg_train_plus/meta.json: data/seg_train/meta.json
	$(MAKE) pick-data
	$(PY) -m safflower_cli.merge_data --train $(SEG_TRAIN_PLUS) --out data/seg_train_plus --force
# PointSafNet: the 30-epoch run, then two 10-epoch warm restarts, each from the best checkpoint before it (lr
# 3e-4, seeds 1 and 2), each kept because its validation mIoU was higher (0.9129 against 0.9098, then 0.9159
# against 0.9129; the rule: the higher validation mIoU ships; both restarts ended on their best epoch); then a
# 4-epoch fine-tune on data/seg_train_plus (seed 3; 0.9192 against 0.9159, its last epoch; 23 min on one core);
# then 4 epochs more with each organ's own brightness and saturation (`--augment transfer_organ`, seed 8; 24 min
# on one core), kept by the development-set rule of docs/results/organ_light_dev (validation mIoU 0.9180, within
# its 0.5-point bound of 0.9192).
weights-pointsafnet: setup data/seg_train/meta.json data/seg_train_plus/meta.json
	$(SAFFLOWER) train --model pointsafnet --data data/seg_train --out runs/pointsafnet --epochs $(EPOCHS_pointsafnet) \
	  --seed 0 --threads 1 --max-minutes $(MINUTES_pointsafnet) --force
	$(SAFFLOWER) train --model pointsafnet --data data/seg_train --out runs/pointsafnet_ft --init runs/pointsafnet/best.pt \
	  --epochs 10 --lr 3e-4 --seed 1 --threads 1 --max-minutes 70 --force
	$(SAFFLOWER) train --model pointsafnet --data data/seg_train --out runs/pointsafnet_ft2 --init runs/pointsafnet_ft/best.pt \
	  --epochs 10 --lr 3e-4 --seed 2 --threads 1 --max-minutes 70 --force
	$(SAFFLOWER) train --model pointsafnet --data data/seg_train_plus --out runs/pointsafnet_ft3 --init runs/pointsafnet_ft2/best.pt \
	  --epochs 4 --lr 3e-4 --seed 3 --threads 1 --max-minutes 40 --force
	$(SAFFLOWER) train --model pointsafnet --data data/seg_train_plus --out runs/pointsafnet_ft4 --init runs/pointsafnet_ft3/best.pt \
	  --epochs 4 --lr 3e-4 --seed 8 --threads 1 --max-minutes 45 --augment transfer_organ --force
	cp runs/pointsafnet_ft4/best.pt assets/weights/pointsafnet.pt
	mkdir -p docs/results/training && cp runs/pointsafnet/run.json docs/results/training/pointsafnet_stage1.json
	cp runs/pointsafnet_ft/run.json docs/results/training/pointsafnet_stage2.json
	cp runs/pointsafnet_ft2/run.json docs/results/training/pointsafnet_stage3.json
	cp runs/pointsafnet_ft3/run.json docs/results/training/pointsafnet_stage4.json
	cp runs/pointsafnet_ft4/run.json docs/results/training/pointsafnet.json
weights-%: setup data/seg_train/meta.json
	$(SAFFLOWER) train --model $* --data data/seg_train --out runs/$* --epochs $(EPOCHS_$*) --seed 0 --threads 1 \
	  --max-minutes $(MINUTES_$*) --force
	cp runs/$*/best.pt assets/weights/$*.pt
	mkdir -p docs/results/training && cp runs/$*/run.json docs/results/training/$*.json
# The xyz-only PointNet++ (no colour input): how much colour carries.
weights-xyz: setup data/seg_train/meta.json
	$(SAFFLOWER) train --model pointnet2 --channels xyz --data data/seg_train --out runs/pointnet2_xyz \
	  --epochs $(EPOCHS_pointnet2_xyz) --seed 0 --threads 1 --max-minutes $(MINUTES_pointnet2_xyz) --force
	cp runs/pointnet2_xyz/best.pt assets/weights/pointnet2_xyz.pt
	mkdir -p docs/results/training && cp runs/pointnet2_xyz/run.json docs/results/training/pointnet2_xyz.json
# The xyz-only PointSafNet (the shipped architecture without colour), one 15-epoch run on one core.
weights-pointsafnet-xyz: setup data/seg_train/meta.json
	$(SAFFLOWER) train --model pointsafnet --channels xyz --data data/seg_train --out runs/pointsafnet_xyz \
	  --epochs $(EPOCHS_pointsafnet_xyz) --seed 0 --threads 1 --max-minutes $(MINUTES_pointsafnet_xyz) --force
	cp runs/pointsafnet_xyz/best.pt assets/weights/pointsafnet_xyz.pt
	mkdir -p docs/results/training && cp runs/pointsafnet_xyz/run.json docs/results/training/pointsafnet_xyz.json

# The shipped checkpoints predate `safflower train` recording the training samples' density (density
# matching, `sample_spacing_m`); this adds it from their training data (the value training now records).
calibrate-weights: setup data/seg_train/meta.json
	for m in $(MODELS) pointnet2_xyz pointsafnet_xyz; do \
	  $(SAFFLOWER) calibrate assets/weights/$$m.pt --data data/seg_train --force || exit 1; \
	done

# README tables: evaluations on the held-out data, benchmarks, then bench/readme_tables.py writes them in.
R := docs/results
SEG_WEIGHTS := $(foreach m,$(MODELS) pointnet2_xyz pointsafnet_xyz,assets/weights/$(m).pt)
results: results-eval results-bench
	$(PY) bench/readme_tables.py
# The evaluations (segmentation, picking, scripted reach and harvest, the shipped SAC agent's perception run),
# then the benchmarks (run them on a quiet machine: they time).
results-eval: setup data
	mkdir -p $(R)
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/seg_train --split val --json $(R)/segmentation_val_matched.json --force
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/seg_train --split val --no-density-matching --json $(R)/segmentation_val_fixed.json --force
	$(PY) bench/voting.py --data data/seg_train --split val > $(R)/voting_val.json
	$(SAFFLOWER) eval-picking --data data/seg_train --split val --weights assets/weights/pointsafnet.pt --variant corrected --votes 1 --json $(R)/picking_val_one_vote.json --force
	$(SAFFLOWER) eval-picking --data data/seg_train --split val --weights assets/weights/pointsafnet.pt --variant corrected --json $(R)/picking_val.json --force
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/heldout_realistic --split test --json $(R)/segmentation.json --force --markdown
	for s in heldout_realistic shifted_realistic heldout_dense; do \
	  $(SAFFLOWER) eval-seg --weights assets/weights/pointsafnet.pt --data data/$$s --split test --per-point --json $(R)/per_point_$$s.json --force || exit 1; \
	done
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/shifted_realistic --split test --json $(R)/segmentation_shifted.json --force --markdown
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/shifted_primitives --split test --json $(R)/segmentation_primitives.json --force
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/shifted_overcast --split test --json $(R)/segmentation_overcast.json --force
	$(SAFFLOWER) eval-picking --data data/shifted_overcast --gt-labels --variant corrected --json $(R)/picking_overcast_gt_corrected.json --force
	$(SAFFLOWER) eval-picking --data data/shifted_overcast --weights assets/weights/pointsafnet.pt --variant corrected --json $(R)/picking_overcast_e2e_corrected.json --force
	$(PY) bench/up_axis.py > $(R)/up_axis.json
	$(PY) bench/ground_scan.py > $(R)/ground_scan.json
	$(SAFFLOWER) eval-picking --data data/heldout_realistic --weights assets/weights/pointsafnet.pt --variant corrected --no-view-point --json $(R)/picking_e2e_no_view_point.json --force
	for s in shifted_realistic:shifted shifted_overcast:overcast; do \
	  $(SAFFLOWER) eval-picking --data data/$${s%%:*} --weights assets/weights/pointsafnet.pt --variant corrected --no-view-point --json $(R)/picking_$${s##*:}_e2e_no_view_point.json --force || exit 1; \
	done
	$(SAFFLOWER) eval-picking --data data/heldout_realistic --weights assets/weights/pointsafnet.pt --variant corrected --estimate-view-point --json $(R)/picking_e2e_estimated_view_point.json --force
	$(SAFFLOWER) eval-picking --data data/shifted_raycast --weights assets/weights/pointsafnet.pt --variant corrected --estimate-view-point --json $(R)/picking_raycast_e2e_estimated_view_point.json --force
	$(SAFFLOWER) eval-picking --data data/shifted_realistic --weights assets/weights/pointsafnet.pt --variant corrected --estimate-view-point --json $(R)/picking_shifted_e2e_estimated_view_point.json --force
	$(SAFFLOWER) eval-picking --data data/shifted_overcast --weights assets/weights/pointsafnet.pt --variant corrected --estimate-view-point --json $(R)/picking_overcast_e2e_estimated_view_point.json --force
	# The geometric rule without the learned per-head correction (PickingConfig.pick_model, on by default) on
	# the held-out sets, end to end: what the correction adds (README table "learned correction").
	for s in heldout_realistic:heldout shifted_realistic:shifted shifted_overcast:overcast heldout7001_realistic:heldout7001; do \
	  $(SAFFLOWER) eval-picking --data data/$${s%%:*} --weights assets/weights/pointsafnet.pt --variant corrected --pick-model none --json $(R)/picking_rule_only_$${s##*:}_e2e.json --force || exit 1; \
	done
	# end to end on the other generator (primitives), the other sensing path (ray-cast) and dense captures
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/shifted_raycast --split test --json $(R)/segmentation_raycast.json --force
	for s in shifted_primitives:primitives shifted_raycast:raycast heldout_dense:dense; do \
	  $(SAFFLOWER) eval-picking --data data/$${s%%:*} --gt-labels --variant corrected --json $(R)/picking_$${s##*:}_gt_corrected.json --force && \
	  $(SAFFLOWER) eval-picking --data data/$${s%%:*} --weights assets/weights/pointsafnet.pt --variant corrected --json $(R)/picking_$${s##*:}_e2e_corrected.json --force || exit 1; \
	done
	for f in $(SHIFT_FACTORS); do \
	  $(SAFFLOWER) eval-seg --weights assets/weights/pointsafnet.pt --data data/factor_$$f --split test --json $(R)/factor_$$f.json --force || exit 1; \
	done
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/heldout_dense --split test --json $(R)/segmentation_dense.json --force
	$(SAFFLOWER) eval-seg --weights $(SEG_WEIGHTS) --data data/heldout_surface --split test --json $(R)/segmentation_surface.json --force
	$(SAFFLOWER) eval-picking --data data/shifted_realistic --gt-labels --variant corrected --json $(R)/picking_shifted_gt_corrected.json --force
	$(SAFFLOWER) eval-picking --data data/shifted_realistic --weights assets/weights/pointsafnet.pt --variant corrected --json $(R)/picking_shifted_e2e_corrected.json --force
	# the same three PointSafNet figures of the shifted set with one vote (what voting changes there; chosen on val)
	$(SAFFLOWER) eval-seg --weights assets/weights/pointsafnet.pt --data data/shifted_realistic --split test --votes 1 --json $(R)/one_vote_shifted.json --force
	$(SAFFLOWER) eval-seg --weights assets/weights/pointsafnet.pt --data data/shifted_realistic --split test --votes 1 --per-point --json $(R)/one_vote_per_point_shifted.json --force
	$(SAFFLOWER) eval-picking --data data/shifted_realistic --weights assets/weights/pointsafnet.pt --variant corrected --votes 1 --json $(R)/one_vote_picking_shifted_e2e.json --force
	for v in paper corrected; do \
	  $(SAFFLOWER) eval-picking --data data/heldout_off --gt-labels --variant $$v --json $(R)/picking_gt_off_$$v.json --force && \
	  $(SAFFLOWER) eval-picking --data data/heldout_realistic --gt-labels --variant $$v --json $(R)/picking_gt_realistic_$$v.json --force && \
	  $(SAFFLOWER) eval-picking --data data/heldout_realistic --weights assets/weights/pointsafnet.pt --variant $$v --json $(R)/picking_e2e_realistic_$$v.json --force --png $(R)/picking_e2e_$$v.png && \
	  $(SAFFLOWER) eval-picking --data data/heldout7001_off --gt-labels --variant $$v --json $(R)/picking7001_gt_off_$$v.json --force && \
	  $(SAFFLOWER) eval-picking --data data/heldout7001_realistic --gt-labels --variant $$v --json $(R)/picking7001_gt_realistic_$$v.json --force && \
	  $(SAFFLOWER) eval-picking --data data/heldout7001_realistic --weights assets/weights/pointsafnet.pt --variant $$v --json $(R)/picking7001_e2e_realistic_$$v.json --force && \
	  $(SAFFLOWER) eval-picking --data data/heldout_fused3_off --gt-labels --variant $$v --json $(R)/picking_fused3_gt_off_$$v.json --force && \
	  $(SAFFLOWER) eval-picking --data data/heldout_fused3_realistic --gt-labels --variant $$v --json $(R)/picking_fused3_gt_realistic_$$v.json --force && \
	  $(SAFFLOWER) eval-picking --data data/heldout_fused3_realistic --weights assets/weights/pointsafnet.pt --variant $$v --json $(R)/picking_fused3_e2e_realistic_$$v.json --force || exit 1; \
	done
	for t in oracle perception; do \
	  $(SAFFLOWER) demo --episodes 100 --target-source $$t --no-video --out runs/scripted_$$t --json $(R)/scripted_$$t.json --force || exit 1; \
	  $(SAFFLOWER) demo --episodes 100 --target-source $$t --no-video --tool-orientation home --out runs/scripted_home_$$t --json $(R)/scripted_home_$$t.json --force || exit 1; \
	done
	for t in perception oracle; do for b in 1 2; do \
	  $(SAFFLOWER) demo --task harvest --episodes 50 --bank-size 50 --bank-seed $$b --target-source $$t --cameras single --no-video \
	    --out runs/harvest_$${t}_bank$$b --json $(R)/harvest_$${t}_bank$$b.json --force || exit 1; \
	done; done
	for c in rig3 single_wrist; do for b in 1 2; do \
	  $(SAFFLOWER) demo --task harvest --episodes 50 --bank-size 50 --bank-seed $$b --cameras $$c --no-video \
	    --out runs/harvest_perception_$${c}_bank$$b --json $(R)/harvest_perception_$${c}_bank$$b.json --force || exit 1; \
	done; done
	# the same scripted agents on SafflowerPick-v2 / SafflowerHarvest-v2 (the TCP site servos) and -v3 (1/60 s substeps)
	for v in v2 v3; do for b in 1 2; do \
	  $(SAFFLOWER) demo --task harvest --env-version $$v --episodes 50 --bank-size 50 --bank-seed $$b --cameras single_wrist --no-video \
	    --out runs/harvest_perception_single_wrist_bank$${b}_$$v --json $(R)/harvest_perception_single_wrist_bank$${b}_$$v.json --force || exit 1; \
	done; done
	for v in v2 v3; do for t in oracle perception; do \
	  $(SAFFLOWER) demo --env-version $$v --episodes 100 --target-source $$t --no-video --out runs/scripted_$${t}_$$v --json $(R)/scripted_$${t}_$$v.json --force || exit 1; \
	done; done
	$(PY) bench/shifted_picks.py --data data/shifted_realistic --split test > $(R)/diagnosis_shifted_picks.json
	for c in single single_wrist; do \
	  $(PY) bench/harvest_misses.py --bank-seed 0 --plants 50 --cameras $$c > $(R)/diagnosis_harvest_misses_bank0_$$c.json || exit 1; \
	done
	# the shipped policies (the runs' final models, bench/ship_agent.py) with this release's perception
	$(SAFFLOWER) eval-agent --model $$(test -d runs/sac_her && echo runs/sac_her || echo assets/agents/reach_sac_her) \
	  --episodes 100 --target-source perception --json $(R)/sac_her/eval100_seed0_perception.json --force
	$(SAFFLOWER) eval-agent --model $$(test -d runs/sac_her && echo runs/sac_her || echo assets/agents/reach_sac_her) \
	  --episodes 100 --target-source perception --env-version v2 --json $(R)/sac_her/eval100_seed0_perception_v2.json --force
	$(SAFFLOWER) eval-agent --model $$(test -d runs/harvest_ppo_demos && echo runs/harvest_ppo_demos || echo assets/agents/harvest_ppo_demos) \
	  --episodes 50 --target-source perception --bank-seed 1000 --json $(R)/harvest_rl/ppo_demos/eval_heldout_perception.json --force
	$(SAFFLOWER) eval-agent --model $$(test -d runs/harvest_ppo_demos_perception && echo runs/harvest_ppo_demos_perception || echo assets/agents/harvest_ppo_demos_perception) \
	  --episodes 50 --target-source perception --bank-seed 1000 --json $(R)/harvest_rl/ppo_demos_perception/eval_heldout_perception.json --force
results-bench: setup
	$(PY) bench/plant_gen.py > $(R)/bench_plant.json
	$(PY) bench/dataset.py > $(R)/bench_dataset.json
	$(PY) bench/perception_speed.py --threads 1 > $(R)/bench_perception.json
	$(PY) bench/env_step.py --rounds 5 --json $(R)/bench_env.json --force > /dev/null
	$(PY) bench/vector_env.py --json $(R)/bench_vector_env.json > /dev/null

# The SAC + HER recipe (about 15 min for 50k steps on this machine) and its 100-episode evaluations.
agent: setup
	mkdir -p $(R)/sac_her
	$(SAFFLOWER) train-agent --out runs/sac_her --seed 0 --force
	cp runs/sac_her/summary.json $(R)/sac_her/summary_seed0.json
	cp runs/sac_her/config.json $(R)/sac_her/config_seed0.json
	cp runs/sac_her/learning_curve.png $(R)/sac_her/learning_curve_seed0.png
	$(SAFFLOWER) eval-agent --model runs/sac_her --episodes 100 --target-source oracle --json $(R)/sac_her/eval100_seed0_oracle.json --force
	$(SAFFLOWER) eval-agent --model runs/sac_her --episodes 100 --target-source perception --json $(R)/sac_her/eval100_seed0_perception.json --force
	$(SAFFLOWER) eval-agent --model runs/sac_her --episodes 100 --plants 64 --bank-seed 0 --target-source oracle --json $(R)/sac_her/eval100_seed0_train_oracle.json --force
	for v in v2 v3; do for t in oracle perception; do \
	  $(SAFFLOWER) eval-agent --model runs/sac_her --episodes 100 --target-source $$t --env-version $$v --json $(R)/sac_her/eval100_seed0_$${t}_$$v.json --force || exit 1; \
	done; done

# The harvest baselines (README "Learning the harvest"): the recipe (PPO started from behaviour cloning of 100
# scripted demonstrations), PPO and SAC without demonstrations, SAC from the same demonstrations (DemoSAC);
# each scored on 50 held-out plants (bank seed 1000, oracle and perception targets) and 50 training plants.
HARVEST_COMMON := --task harvest --obs-mode state --gamma 0.98 --net-arch 256,256 --eval-freq 10000 --eval-episodes 20 --checkpoint-freq 0 --seed 0
HARVEST_PPO := --algo ppo --n-envs 4 --n-steps 512 --n-epochs 5 --batch-size 256
HARVEST_RUN_ppo_demos := $(HARVEST_PPO) --demo-episodes 100 --steps 120000 --learning-rate 3e-5 --clip-range 0.05
HARVEST_RUN_ppo := $(HARVEST_PPO) --steps 150000 --learning-rate 3e-4
HARVEST_RUN_sac := --algo sac --steps 60000 --learning-rate 3e-4 --tau 0.005
HARVEST_RUN_sac_demos := --algo sac --demo-episodes 100 --steps 40000 --learning-rate 3e-4 --tau 0.005 --ent-coef auto_0.01
# The recipe trained on the perception targets it is scored on (a perception cache of 4 per plant makes them
# as cheap as oracle ones; the evaluation perceives afresh every episode).
HARVEST_RUN_ppo_demos_perception := $(HARVEST_RUN_ppo_demos) --target-source perception --env-kwargs '{"perception_cache": 4}'
HARVEST_RUNS := ppo_demos ppo sac sac_demos ppo_demos_perception
agent-harvest: setup $(foreach r,$(HARVEST_RUNS),agent-harvest-$(r))
agent-harvest-%: setup
	mkdir -p $(R)/harvest_rl/$*
	$(SAFFLOWER) train-agent $(HARVEST_COMMON) $(HARVEST_RUN_$*) --out runs/harvest_$* --no-progress --force > $(R)/harvest_rl/$*/train_stdout.json
	cp runs/harvest_$*/summary.json runs/harvest_$*/config.json runs/harvest_$*/learning_curve.png $(R)/harvest_rl/$*/
	$(SAFFLOWER) eval-agent --model runs/harvest_$* --episodes 50 --target-source oracle --bank-seed 1000 --json $(R)/harvest_rl/$*/eval_heldout_oracle.json --no-progress --force > /dev/null
	$(SAFFLOWER) eval-agent --model runs/harvest_$* --episodes 50 --target-source perception --bank-seed 1000 --json $(R)/harvest_rl/$*/eval_heldout_perception.json --no-progress --force > /dev/null
	$(SAFFLOWER) eval-agent --model runs/harvest_$* --episodes 50 --target-source oracle --bank-seed 0 --json $(R)/harvest_rl/$*/eval_train_oracle.json --no-progress --force > /dev/null

# The shipped policies (assets/agents/): the harvest recipe's and the reach recipe's run folders, without
# their optimiser state (`safflower eval-agent --model assets/agents/<run> --bank-seed B`).
ship-agents: setup
	$(PY) bench/ship_agent.py runs/harvest_ppo_demos harvest_ppo_demos --force
	$(PY) bench/ship_agent.py runs/harvest_ppo_demos_perception harvest_ppo_demos_perception --force
	$(PY) bench/ship_agent.py runs/sac_her reach_sac_her --force

# The second seed of the README's SAC table (training only).
agent-seed1: setup
	mkdir -p $(R)/sac_her
	$(SAFFLOWER) train-agent --out runs/sac_her_seed1 --seed 1 --force
	cp runs/sac_her_seed1/summary.json $(R)/sac_her/summary_seed1.json
	cp runs/sac_her_seed1/config.json $(R)/sac_her/config_seed1.json

gallery: setup
	$(PY) docs/make_gallery.py --out docs/randomised_plants.png

bench: setup
	for b in bench/*.py; do echo "== $$b"; $(PY) $$b; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
