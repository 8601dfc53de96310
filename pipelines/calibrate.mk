# The calibration pipeline, one pattern rule per artefact. Variables of the session (RECORDINGS,
# CALIBRATION, VERIFICATION, FITS, FIT_<fit>, FITFLAGS_<fit>, VICON_<rec>, ENCODERS_<rec>, ROBOT, BOARD; closed
# loop: RUNS, CL_TARGETS, CL_RATE_HZ, RUN_ROBOT_<run>, and VICON_/ENCODERS_ of each run) come
# from $(O)/plan.mk, which dhcal-plan writes from session.json.
#
#   raw vicon.csv      -> <rec>/mocap.mcap            dhcal-ingest-vicon
#   raw encoders.csv   -> <rec>/joints.mcap           dhcal-ingest-encoders
#   mocap + board      -> <rec>/cavities.json         dhcal-table
#   joints + cavities  -> <rec>/observations.json     dhcal-extract
#   recordings of fit  -> fit-<fit>/calibration.observations.json   dhcal-extract --merge
#   observations       -> fit-<fit>/calibrated.robot.json + fit.json dhcal-fit
#   verification recs  -> verification.observations.json            dhcal-extract --merge
#   targets + a run's model -> <run>/setpoints.json   dhcal-compensate   (closed loop, RUNS)
#   a run's mocap      -> <run>/base.json             dhcal-table --base-only (no board needed)
#   run's recordings + setpoints -> <run>/run.json    dhcal-extract --run
#   models (+ runs)    -> verification.json           dhcal-verify
#   everything         -> report.md + report.html     dhcal-report

$(O)/%/mocap.mcap: $$(VICON_$$*) $(BIN)/dhcal-ingest-vicon
	@mkdir -p $(@D)
	$(BIN)/dhcal-ingest-vicon --input $< --output $@

$(O)/%/joints.mcap: $$(ENCODERS_$$*) $(SESSION_JSON) $$(ROBOT) $(BIN)/dhcal-ingest-encoders
	@mkdir -p $(@D)
	$(BIN)/dhcal-ingest-encoders --input $< --session $(SESSION_JSON) --output $@

$(O)/%/cavities.json: $(O)/%/mocap.mcap $$(BOARD) $(SESSION_JSON) $(BIN)/dhcal-table
	$(BIN)/dhcal-table --board $(BOARD) --mocap $< --session $(SESSION_JSON) --output $@

$(O)/%/observations.json: $(O)/%/joints.mcap $(O)/%/cavities.json $(O)/%/mocap.mcap $$(ROBOT) $(SESSION_JSON) $(BIN)/dhcal-extract
	$(BIN)/dhcal-extract --session $(SESSION_JSON) --recording $* --robot $(ROBOT) \
	  --joints $(O)/$*/joints.mcap --cavities $(O)/$*/cavities.json --mocap $(O)/$*/mocap.mcap --output $@

$(O)/fit-%/calibration.observations.json: $$(foreach r,$$(FIT_$$*),$(O)/$$(r)/observations.json) $(BIN)/dhcal-extract
	@mkdir -p $(@D)
	$(BIN)/dhcal-extract --merge $(filter %.json,$^) --output $@

$(O)/fit-%/calibrated.robot.json $(O)/fit-%/fit.json: $(O)/fit-%/calibration.observations.json $$(ROBOT) $(BIN)/dhcal-fit \
    $(O)/fit-%/fit.flags $$(call unless_all,$(O)/fit-$$*/calibrated.robot.json $(O)/fit-$$*/fit.json)
	$(BIN)/dhcal-fit --robot $(ROBOT) --observations $< --output $(O)/fit-$*/calibrated.robot.json \
	  --report $(O)/fit-$*/fit.json --quiet $(FITFLAGS_$*) $(FIT_FLAGS)

$(O)/verification.observations.json: $$(foreach r,$$(VERIFICATION),$(O)/$$(r)/observations.json) $(BIN)/dhcal-extract
	$(BIN)/dhcal-extract --merge $(filter %.json,$^) --output $@

$(O)/verification.json: $(O)/verification.observations.json $$(ROBOT) $(TRUTH) \
    $$(foreach f,$$(FITS),$(O)/fit-$$(f)/calibrated.robot.json) $$(foreach r,$$(RUNS),$(O)/$$(r)/run.json) $(BIN)/dhcal-verify
	$(BIN)/dhcal-verify --nominal $(ROBOT) $(foreach f,$(FITS),--calibrated $(f)=$(O)/fit-$(f)/calibrated.robot.json) \
	  $(if $(TRUTH),--truth $(TRUTH)) --observations $< $(foreach r,$(RUNS),--run $(O)/$(r)/run.json) --output $@

# Closed loop: a run's model turns the session's targets into joint setpoints (which the arm,
# or in simulation `dhcal-simulate --execute`, then runs); the run's recordings go through the
# same ingest and registration as any recording, and extraction pairs them with the setpoints.
$(O)/%/setpoints.json: $(CL_TARGETS) $$(RUN_ROBOT_$$*) $$(ROBOT) $(SESSION_JSON) $(BIN)/dhcal-compensate
	@mkdir -p $(@D)
	$(BIN)/dhcal-compensate --robot $(RUN_ROBOT_$*) --nominal $(ROBOT) --session $(SESSION_JSON) \
	  --targets $(CL_TARGETS) --rate-hz $(CL_RATE_HZ) --output $@

# `make setpoints`: every run's setpoints, to execute on the arm. Naming them here also makes
# them files that "ought to exist", so make chains a simulated run's raw files through them.
setpoints: $(foreach r,$(RUNS),$(O)/$(r)/setpoints.json)

# A run needs the base frame only: its registration leaves the board out, so the board may be
# out of view or away while the arm runs.
$(O)/%/base.json: $(O)/%/mocap.mcap $(SESSION_JSON) $(BIN)/dhcal-table
	$(BIN)/dhcal-table --base-only --mocap $< --session $(SESSION_JSON) --output $@

$(O)/%/run.json: $(O)/%/joints.mcap $(O)/%/base.json $(O)/%/mocap.mcap $(O)/%/setpoints.json $$(ROBOT) $(SESSION_JSON) $(BIN)/dhcal-extract
	$(BIN)/dhcal-extract --session $(SESSION_JSON) --run $* --robot $(ROBOT) --setpoints $(O)/$*/setpoints.json \
	  --joints $(O)/$*/joints.mcap --cavities $(O)/$*/base.json --mocap $(O)/$*/mocap.mcap --output $@

# Both pages come from one run: a grouped target (&:), so make runs the recipe once for both.
$(O)/report.md $(O)/report.html &: $(O)/verification.json $$(foreach f,$$(FITS),$(O)/fit-$$(f)/fit.json) $$(ROBOT) $(TRUTH) $(SESSION_JSON) $(BIN)/dhcal-report
	$(BIN)/dhcal-report --session $(SESSION_JSON) --nominal $(ROBOT) --verification $< \
	  $(foreach f,$(FITS),--fit $(O)/fit-$(f)) $(if $(TRUTH),--truth $(TRUTH)) --output $(O)/report.md \
	  --html $(O)/report.html

# `make calibrate` names report.md; the HTML page is part of it too (remade if it goes missing).
calibrate: $(O)/report.html
