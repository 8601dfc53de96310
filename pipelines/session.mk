# Which session: RAW is its folder of raw recordings, O its artefact folder. The demo session is
# simulated from pipelines/demo/ (truth = the paper's Table 5 "normal" fit, nominal = Table 2,
# plus joint backlash), deterministically, so it need not be committed.

ifeq ($(SESSION),demo)
NAME := demo
RAW := $(OUT)/demo/raw
DEMO := pipelines/demo
TRUTH := $(RAW)/truth.robot.json

$(RAW)/session.json: $(DEMO)/scenario.json $(DEMO)/truth.robot.json $(DEMO)/nominal.robot.json $(BIN)/dhcal-simulate \
    $$(call unless_all,$$(DEMO_RAW))
	$(BIN)/dhcal-simulate --truth $(DEMO)/truth.robot.json --scenario $(DEMO)/scenario.json --output-dir $(RAW)

# The same run writes every other raw file, after session.json.
$(RAW)/%: $(RAW)/session.json ;
else
# SESSION may name the folder or its session.json.
RAW := $(patsubst %/,%,$(if $(filter %.json,$(SESSION)),$(dir $(SESSION)),$(SESSION)))
NAME := $(notdir $(RAW))
# A session that knows its truth (a simulated one) gets the noise floor in its tables.
TRUTH := $(wildcard $(RAW)/truth.robot.json)
endif

O := $(OUT)/$(NAME)
SESSION_JSON := $(RAW)/session.json

# The session's plan: which kind of session (recorded or static poses) and its variables.
$(O)/plan.mk: $(SESSION_JSON) $(BIN)/dhcal-plan
	@mkdir -p $(@D)
	$(BIN)/dhcal-plan --session $< --output $@

# A simulated session (the demo, or a folder dhcal-simulate wrote, which holds the scenario) has
# its closed-loop runs executed by the simulator once dhcal-compensate has made their setpoints:
# the raw files of run <r> come from $(O)/<r>/setpoints.json, so the graph stays a DAG
# (calibration recordings -> fit -> setpoints -> run recordings -> run.json -> verification).
ifneq ($(if $(DEMO),1,$(wildcard $(RAW)/scenario.json)),)
$(RAW)/closed-loop/%/vicon.csv $(RAW)/closed-loop/%/encoders.csv: $(O)/%/setpoints.json $(RAW)/scenario.json \
    $(RAW)/truth.robot.json $(RAW)/session.json $(BIN)/dhcal-simulate \
    $$(call unless_all,$(RAW)/closed-loop/$$*/vicon.csv $(RAW)/closed-loop/$$*/encoders.csv)
	$(BIN)/dhcal-simulate --execute $< --run $* --session $(RAW)/session.json --truth $(RAW)/truth.robot.json \
	  --scenario $(RAW)/scenario.json --output-dir $(@D)
endif
