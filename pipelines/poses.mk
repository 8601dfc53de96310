# The pipeline of a static-pose session (session.json of schema dhcal.pose-session/1): a real
# robot's URDF and a table of measured poses, no Vicon or encoder recordings, no separate
# verification recording. One pattern rule per artefact; the variables (URDF, URDF_BASE,
# URDF_TIP, URDF_POINT, POSES, POSES_FLAGS, CV_FOLDS, CV_SEED, CV_FOLD_IDS, FITS, FITFLAGS_<fit>)
# come from $(O)/plan.mk, which dhcal-plan writes from session.json.
#
#   URDF chain        -> robot.json                              dhcal-model import-urdf
#   pose table        -> observations.json                       dhcal-ingest-poses
#   observations      -> fit-<fit>/calibrated.robot.json + fit.json   dhcal-fit, every point
#   observations      -> folds/folds.json, folds/fold-<k>.{train,test}.observations.json
#                                                                dhcal-crossval split
#   fold k's training -> folds/fold-<k>/<fit>/calibrated.robot.json   dhcal-fit, per fit and for
#                        `registration` (the base pose and the tool point alone: the baseline)
#   every fold model  -> crossval.json                           dhcal-crossval pool
#   first fit         -> calibrated.urdf                         dhcal-model urdf --onto
#   everything        -> report.md + report.html                 dhcal-report --crossval

# The baseline: registration alone (base pose and tool point fitted, every DH parameter at its
# URDF value; --free beats a --fix glob).
FITFLAGS_registration := --fix '*'
CV_MODELS := registration $(FITS)
FIRST_FIT := $(firstword $(FITS))

$(O)/robot.json: $(URDF) $(SESSION_JSON) $(BIN)/dhcal-model
	@mkdir -p $(@D)
	$(BIN)/dhcal-model import-urdf --urdf $(URDF) --base $(URDF_BASE) --tip $(URDF_TIP) \
	  --point $(URDF_POINT) --output $@

$(O)/observations.json: $(POSES) $(O)/robot.json $(SESSION_JSON) $(BIN)/dhcal-ingest-poses
	$(BIN)/dhcal-ingest-poses --input $(POSES) --robot $(O)/robot.json $(POSES_FLAGS) --output $@

$(O)/fit-%/calibrated.robot.json $(O)/fit-%/fit.json: $(O)/observations.json $(O)/robot.json $(SESSION_JSON) $(BIN)/dhcal-fit \
    $(O)/fit-%/fit.flags $$(call unless_all,$(O)/fit-$$*/calibrated.robot.json $(O)/fit-$$*/fit.json)
	@mkdir -p $(@D)
	$(BIN)/dhcal-fit --robot $(O)/robot.json --observations $< --output $(O)/fit-$*/calibrated.robot.json \
	  --report $(O)/fit-$*/fit.json --quiet $(FITFLAGS_$*) $(FIT_FLAGS)

$(O)/folds/folds.json: $(O)/observations.json $(SESSION_JSON) $(BIN)/dhcal-crossval \
    $$(call unless_all,$(foreach k,$(CV_FOLD_IDS),$(O)/folds/fold-$(k).train.observations.json $(O)/folds/fold-$(k).test.observations.json))
	@mkdir -p $(@D)
	$(BIN)/dhcal-crossval split --observations $< --folds $(CV_FOLDS) --seed $(CV_SEED) --output-dir $(@D)

# The same run writes every fold's files, before folds.json.
$(O)/folds/%.observations.json: $(O)/folds/folds.json ;

# Fold <k>'s model of fit <f>: the stem is `<k>/<f>`.
fold_of = $(firstword $(subst /, ,$(1)))
fit_of = $(lastword $(subst /, ,$(1)))
$(O)/folds/fold-%/calibrated.robot.json $(O)/folds/fold-%/fit.json: \
    $(O)/folds/fold-$$(call fold_of,$$*).train.observations.json $(O)/robot.json $(SESSION_JSON) $(BIN)/dhcal-fit \
    $(O)/folds/fold-%/fit.flags $$(call unless_all,$(O)/folds/fold-$$*/calibrated.robot.json $(O)/folds/fold-$$*/fit.json)
	@mkdir -p $(@D)
	$(BIN)/dhcal-fit --robot $(O)/robot.json --observations $< --output $(@D)/calibrated.robot.json \
	  --report $(@D)/fit.json --quiet $(FITFLAGS_$(call fit_of,$*)) $(FIT_FLAGS)

$(O)/crossval.json: $(O)/folds/folds.json \
    $(foreach m,$(CV_MODELS),$(foreach k,$(CV_FOLD_IDS),$(O)/folds/fold-$(k)/$(m)/calibrated.robot.json)) $(BIN)/dhcal-crossval
	$(BIN)/dhcal-crossval pool --folds $< \
	  $(foreach m,$(CV_MODELS),--model '$(m)=$(O)/folds/fold-{k}/$(m)/calibrated.robot.json') --output $@

$(O)/calibrated.urdf: $(O)/fit-$(FIRST_FIT)/calibrated.robot.json $(URDF) $(BIN)/dhcal-model
	$(BIN)/dhcal-model urdf --robot $< --onto $(URDF) --base $(URDF_BASE) --tip $(URDF_TIP) \
	  --point $(URDF_POINT) --output $@

# Both pages from one run (a grouped target).
$(O)/report.md $(O)/report.html &: $(O)/crossval.json $(foreach f,$(FITS),$(O)/fit-$(f)/fit.json) \
    $(O)/robot.json $(O)/calibrated.urdf $(SESSION_JSON) $(BIN)/dhcal-report
	$(BIN)/dhcal-report --poses --session $(SESSION_JSON) --nominal $(O)/robot.json --crossval $< \
	  $(foreach f,$(FITS),--fit $(O)/fit-$(f)) --urdf $(O)/calibrated.urdf --output $(O)/report.md \
	  --html $(O)/report.html

calibrate: $(O)/report.html
