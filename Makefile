# The project's everyday commands. `./setup.sh` installs what they need.
PYTHON ?= python3
ASMCGEN = $(PYTHON) -m asmcgen
# The shipped configurations, each committed as generated/<name>/.
SHIPPED = $(basename $(notdir $(wildcard asmcgen/configs/*.toml)))
# The fleet: configurations written by `asmcgen tune` from asmcgen/configs/vehicles/<name>.toml.
FLEET = crazyflie f450 ardrone2_tuned paper_tuned

.PHONY: demo generate check tune paper firmware pil fuzz lint test mutate clean

# The main job on the default configuration (the paper's Tables 1-2).
demo: generate
	$(ASMCGEN) sil
	$(ASMCGEN) simulate --scenario paper -o out/asmc-paper

# Re-tune the fleet from its vehicles (then `make generate`).
tune:
	for c in $(FLEET); do $(ASMCGEN) tune asmcgen/configs/vehicles/$$c.toml -o asmcgen/configs/$$c.toml || exit 1; done

# Refresh the committed generated code, and the firmware Makefile's flags from asmcgen/cflags.py.
generate:
	for c in $(SHIPPED); do $(ASMCGEN) generate asmcgen/configs/$$c.toml || exit 1; done
	$(PYTHON) -m asmcgen.flags_mk firmware_stub/flags.mk

# Fail, with a diff, if the committed generated code is stale.
check:
	for c in $(SHIPPED); do $(ASMCGEN) generate --check asmcgen/configs/$$c.toml || exit 1; done
	$(PYTHON) -m asmcgen.flags_mk --check firmware_stub/flags.mk

# Section 4.1 with ASMC, LQR and ADRC: figures, CSVs and report.md in out/paper/.
paper:
	$(ASMCGEN) paper -o out/paper

# The AR.Drone 2.0 firmware in build/ardrone2/, and its processor-in-the-loop check.
firmware:
	$(ASMCGEN) build --target ardrone2 -o build

pil:
	$(ASMCGEN) pil

# Every law's step and the firmware's parsers under ASan and UBSan, 10^6 hostile inputs each.
fuzz:
	$(ASMCGEN) fuzz --iterations 1000000

# ruff (lint and format) and mypy (types) as configured in pyproject.toml; the first step of
# `make test`, so a finding fails the tests. `ruff format asmcgen tests` fixes the formatting.
lint:
	$(PYTHON) -m ruff check asmcgen tests
	$(PYTHON) -m ruff format --check asmcgen tests
	$(PYTHON) -m mypy

test: lint
	$(PYTHON) -m pytest -q

# Mutation testing (not in CI: about 40 minutes on two cores): a seeded sample of mutants of the
# files of asmcgen/mutation/targets.toml, each against the tests that cover its file, in copies
# of the tree. Fails under the threshold kept in that file.
mutate:
	$(PYTHON) -m asmcgen.mutation

clean:
	rm -rf out build .pytest_cache .mypy_cache .ruff_cache
