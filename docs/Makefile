# Build the documentation: `make html` (gallery executed), `make html-noplot`
# (gallery not executed), `make clean`.  Warnings are errors, as in CI.

SPHINXBUILD ?= python -m sphinx
SPHINXOPTS ?= -W --keep-going

.PHONY: html html-noplot clean

html:
	$(SPHINXBUILD) $(SPHINXOPTS) -b html . _build/html

html-noplot:
	FJCTL_DOCS_GALLERY=0 $(SPHINXBUILD) $(SPHINXOPTS) -b html . _build/html

clean:
	rm -rf _build auto_examples gen_modules sg_execution_times.rst
