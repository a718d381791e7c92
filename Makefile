# The two commands of the README:
#   make demo   set up, then run the paper's five-follower mission (recorded, summary, plots)
#   make test   set up, then run the whole test suite
.PHONY: setup demo test bench clean

setup:
	@scripts/setup

demo: setup
	@scripts/demo

test: setup
	@scripts/test

bench: setup
	@.venv/bin/python benchmarks/bench_synthesis.py

clean:
	rm -rf build .venv runs
