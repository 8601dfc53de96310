# Every file of the session's graph is named here as a target, so that none is an intermediate
# file of make's implicit-rule chains: make remakes any one that is missing (a bare `.SECONDARY:`
# also kept them, but made every file intermediate, so a deleted one was never remade) and never
# deletes one. GNU make 4.3 has no .NOTINTERMEDIATE; a rule without a recipe names a file and
# leaves its recipe to the pattern rules of calibrate.mk and session.mk.
#
# Flags that shape an artefact are prerequisites of it through a stamp file holding their value
# (`fit-<fit>/fit.flags` for the fit's own flags and FIT_FLAGS, `report.png.flags` for the render variables), rewritten
# while make reads its makefiles and only when the value changes: a changed FIT_FLAGS re-makes
# every fit and what depends on it, a changed fit entry of session.json that fit, the same flags again make nothing.

ifeq ($(SESSION_KIND),poses)
SESSION_FILES := $(SESSION_JSON) $(URDF) $(POSES)
FOLD_FITS := $(foreach k,$(CV_FOLD_IDS),$(foreach m,$(CV_MODELS),$(O)/folds/fold-$(k)/$(m)))
ARTEFACTS := $(O)/plan.mk $(O)/robot.json $(O)/observations.json $(O)/folds/folds.json \
  $(foreach k,$(CV_FOLD_IDS),$(O)/folds/fold-$(k).train.observations.json $(O)/folds/fold-$(k).test.observations.json) \
  $(foreach d,$(addprefix $(O)/fit-,$(FITS)) $(FOLD_FITS),$(d)/calibrated.robot.json $(d)/fit.json) \
  $(O)/crossval.json $(O)/calibrated.urdf
else
SESSION_FILES := $(SESSION_JSON) $(ROBOT) $(BOARD) $(TRUTH) $(CL_TARGETS) \
  $(foreach r,$(RECORDINGS) $(RUNS),$(VICON_$(r)) $(ENCODERS_$(r))) \
  $(if $(DEMO),$(RAW)/scenario.json)
ARTEFACTS := $(O)/plan.mk \
  $(foreach r,$(RECORDINGS) $(RUNS),$(O)/$(r)/mocap.mcap $(O)/$(r)/joints.mcap) \
  $(foreach r,$(RECORDINGS),$(O)/$(r)/cavities.json $(O)/$(r)/observations.json) \
  $(foreach f,$(FITS),$(addprefix $(O)/fit-$(f)/,calibration.observations.json calibrated.robot.json fit.json)) \
  $(if $(VERIFICATION),$(O)/verification.observations.json) \
  $(foreach r,$(RUNS),$(O)/$(r)/setpoints.json $(O)/$(r)/base.json $(O)/$(r)/run.json)

endif

$(sort $(SESSION_FILES) $(ARTEFACTS)):

# One recipe writes several files (a fit's model and report, a simulated run's two recordings,
# the demo's raw session): make judges each file alone, so the files that exist may be found up to
# date, and their consumers not remade, before the missing one runs the recipe. unless_all(files)
# is a prerequisite of such a rule (expanded with it, .SECONDEXPANSION): FORCE when one of
# the files is missing, so the recipe runs the first time any of them is considered.
unless_all = $(if $(filter-out $(wildcard $(1)),$(1)),FORCE)
.PHONY: FORCE
FORCE:
DEMO_RAW := $(if $(DEMO),$(RAW)/scenario.json $(ROBOT) $(BOARD) $(TRUTH) $(CL_TARGETS) \
  $(foreach r,$(RECORDINGS),$(VICON_$(r)) $(ENCODERS_$(r))))

# flags_stamp(file,variable): write the variable's value to file unless it already holds it.
define flags_stamp
ifneq ($$(wildcard $(1))x$$(file <$(1)),$(1)x$$($(2)))
$$(shell mkdir -p $(dir $(1)))
$$(file >$(1),$$($(2)))
endif
endef
RENDER_FLAGS = $(CHROMIUM) $(RENDER_WIDTH)
# A fit's stamp holds its own flags (the session's free / fix lists, FITFLAGS_<fit>) and FIT_FLAGS.
$(foreach f,$(FITS),$(eval FIT_STAMP_$(f) = $$(strip $$(FITFLAGS_$(f)) $$(FIT_FLAGS)))$(eval $(call flags_stamp,$(O)/fit-$(f)/fit.flags,FIT_STAMP_$(f))))
$(foreach d,$(FOLD_FITS),$(eval $(call flags_stamp,$(d)/fit.flags,FIT_FLAGS)))
$(if $(filter render $(O)/report.png,$(MAKECMDGOALS)),$(eval $(call flags_stamp,$(O)/report.png.flags,RENDER_FLAGS)))
