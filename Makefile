# Thin aliases for scripts/dev.sh (which needs nothing but Python, so the README uses it directly).
.PHONY: setup demo test bench
setup demo test bench:
	bash scripts/dev.sh $@
