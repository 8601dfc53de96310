# Stage binaries. Each is rebuilt when its crate or dhcal-core changes, and is a prerequisite of
# the artefacts it makes, so a changed stage re-runs exactly the artefacts downstream of it.

# (The MCAP channel schemas are compiled into dhcal-core: a changed schema is a changed core.)
CORE_SRC := $(wildcard stages/core/src/*.rs stages/core/src/*/*.rs) stages/core/Cargo.toml \
  schemas/mocap.v1.schema.json schemas/joints.v1.schema.json schemas/setpoint.v1.schema.json
stage_src = $(wildcard stages/$(1)/src/*.rs stages/$(1)/src/*/*.rs) stages/$(1)/Cargo.toml

ifdef PREBUILT
# PREBUILT=1: use the binaries in $(BIN) as they are (the end-to-end tests run make this way,
# inside `cargo test`, where a nested cargo build would wait on cargo's lock).
$(BIN)/dhcal-%: ;
else
$(BIN)/dhcal-%: $$(call stage_src,$$*) $(CORE_SRC) Cargo.lock
	$(CARGO) build --release --quiet -p dhcal-$* --bin dhcal-$*
	@touch $@
endif
