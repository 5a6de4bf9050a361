# The two commands of the README: `make run` (the main job) and `make test`.
# Each sets itself up on a fresh machine: a .venv with the project and, when running as
# root with apt-get, the Debian libraries the external renderers need.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Exact versions and sha256 hashes of every Python dependency (all extras); `make lock` updates it.
LOCK := requirements.lock
# Mesa's software EGL for pyrender; libLLVM 19 for Mitsuba's llvm variant; Mesa's
# lavapipe Vulkan driver and the Vulkan loader for pygfx (wgpu); chromium for the
# report's browser tests; bubblewrap sandboxes candidate renderers.
DEB_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libllvm19 mesa-vulkan-drivers libvulkan1 chromium \
  bubblewrap
OUT ?= reports/latest
JOBS ?= 1

.PHONY: setup sysdeps run test lint bench golden clean lock

setup: sysdeps $(STAMP)

sysdeps:
	@if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  missing=""; for p in $(DEB_PACKAGES); do \
	    dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	  done; \
	  if [ -n "$$missing" ]; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	  fi; \
	else \
	  echo "note: not root or no apt-get; external renderers need the Debian packages: $(DEB_PACKAGES)"; \
	fi

$(STAMP): pyproject.toml $(LOCK) examples/mini_raster/pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --require-hashes --no-deps -r $(LOCK)
	# the project itself, from this work tree (its dependencies are all in the lock)
	$(BIN)/python -m pip install -q --no-deps -e .
	# the example candidate, installed as an outside package is (entry point "mini")
	$(BIN)/python -m pip install -q --no-deps -e examples/mini_raster
	@touch $(STAMP)

run: setup
	$(BIN)/conformance run --renderer oracle,pyrender,mitsuba,pygfx,mini --out $(OUT) --jobs $(JOBS); \
	  status=$$?; \
	  if $(BIN)/conformance sweep --quick --out $(OUT)/sweep >$(OUT)/sweep.log 2>&1; then \
	    $(BIN)/conformance report $(OUT) >/dev/null; \
	  else echo "sweep failed: see $(OUT)/sweep.log"; fi; \
	  echo "report: $(OUT)/index.html"; exit $$status

lint: setup
	$(BIN)/ruff check .

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

bench: setup
	$(BIN)/python -m pytest -q tests/benchmarks --benchmark-only

golden: setup
	$(BIN)/conformance golden regenerate

# Regenerate requirements.lock after changing the dependencies in pyproject.toml
# (pip-compile in its own venv, so the project's .venv stays as the lock makes it).
lock:
	@test -x .venv-lock/bin/pip-compile || { $(PYTHON) -m venv .venv-lock && .venv-lock/bin/python -m pip install -q pip-tools; }
	.venv-lock/bin/pip-compile --quiet --generate-hashes --allow-unsafe --strip-extras --extra all \
	  --no-emit-index-url --no-emit-find-links -o $(LOCK) pyproject.toml
	# the project itself is not a locked dependency (it is installed from the work tree)
	$(PYTHON) -c "import re, pathlib; p = pathlib.Path('$(LOCK)'); p.write_text(re.sub(r'# WARNING: pip install will require[^\n]*\n#[^\n]*\ngfx-oracle @ [^\n]*\n(    #[^\n]*\n)*', '', p.read_text()))"

clean:
	rm -rf $(VENV) reports/latest
