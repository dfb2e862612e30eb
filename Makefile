# The two commands of the tuna workspace (see README.md):
#   make run    set up if needed, then swim the default gait in the simulator and record it
#   make test   set up if needed, then run the whole test suite
#   make firmware   the board's firmware image (firmware/, docs/firmware.md)
#   make ray    the optional Ray extra (requirements-ray.txt): tuna sweep|optimize --executor ray
.PHONY: setup run test lint clean firmware ray

setup:
	@bash scripts/setup.sh

run: setup
	@./tuna run

ray: setup
	@bash scripts/setup-ray.sh

test: setup
	@bash scripts/setup-test-tools.sh
	@bash scripts/setup-ray.sh
	@scripts/with-env python -m pytest -c pytest.ini

firmware:
	@bash scripts/setup-test-tools.sh firmware
	@$(MAKE) -s -C firmware firmware

lint: setup
	@scripts/with-env python -m flake8 src tests bench

clean:
	rm -rf build install log
