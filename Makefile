# Context-Nav: two commands for users, `make run` and `make test`. Both create .venv when missing and
# install the project into it; a stamp file makes the install step a no-op when nothing changed.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
PYTEST_ARGS ?=

.PHONY: install run test clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@# open3d needs the system libusb; install it when missing (root, or sudo where present).
	@ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null; } \
	  || echo "warning: could not install libusb-1.0-0; open3d will not import"
	$(PY) -m pip install -q --disable-pip-version-check torch==2.13.0
	$(PY) -m pip install -q --disable-pip-version-check -e '.[all,dev]'
	@touch $(STAMP)

run: install
	$(VENV)/bin/contextnav up

test: install
	$(PY) -m pytest $(PYTEST_ARGS)

clean:
	rm -rf run artifacts .pytest_cache
