# Convenience wrappers around dev.py (which needs nothing but python3).
PYTHON ?= python3
.PHONY: demo test bench study clean
demo:
	$(PYTHON) dev.py demo
test:
	$(PYTHON) dev.py test
bench:
	$(PYTHON) dev.py bench
study:
	$(PYTHON) dev.py study
clean:
	rm -rf .venv build *.egg-info
