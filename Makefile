# The project's everyday commands. `./setup.sh` installs what they need.
PYTHON ?= python3
ASMCGEN = $(PYTHON) -m asmcgen

.PHONY: demo generate check test clean

# The main job on the default configuration (the paper's Tables 1-2).
demo: generate
	$(ASMCGEN) sil
	$(ASMCGEN) simulate --scenario paper -o out/asmc-paper

# Refresh the committed generated code.
generate:
	$(ASMCGEN) generate

# Fail, with a diff, if the committed generated code is stale.
check:
	$(ASMCGEN) generate --check

test:
	$(PYTHON) -m pytest -q

clean:
	rm -rf out build .pytest_cache
