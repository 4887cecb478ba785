# The paper's workflow (photos -> PB -> BBD -> optimum -> verification); see README.md.
# Until every stage exists this stops with a message naming what is missing.
all: $(STAMP)
	@missing=""; \
	for tool in beakfit planter-mesh dem-run doe optimize; do \
	  $(BIN)/$$tool --help >/dev/null 2>&1 || missing="$$missing $$tool"; \
	done; \
	echo "make: the workflow is not wired yet (issue 9); stages present:"; \
	for tool in beakfit planter-mesh dem-run doe optimize; do $(BIN)/$$tool --help | sed -n '/Commands:/,$$p' | head -20 | sed "s/^/  $$tool /"; done; \
	exit 1
