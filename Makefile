# The course's commands. Each target creates the virtual environment first if
# it is missing (or older than requirements.txt / pyproject.toml).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
export OMP_NUM_THREADS := 1
export PYTHONHASHSEED := 0
export SDL_VIDEODRIVER := dummy
unexport MPLBACKEND

.PHONY: book test unit unit-student unit-library nbval nbval-first nbval-rest html browser notebooks student lab clean clean-cache help

help:
	@echo "make book      set up, then build the HTML book into _build/html"
	@echo "make test      set up, then unit tests, nbval on every chapter, the -W build and the browser check"
	@echo "make notebooks every chapter as an .ipynb in _build/notebooks"
	@echo "make student   the student edition (solutions removed) in student/; FORCE=1 also replaces notebooks you changed (backups kept)"
	@echo "make lab       the student edition in JupyterLab (FULL=1: the full edition, _build/notebooks)"
	@echo "make clean     remove _build (keeps trained models and student/); make clean-cache removes the models too"

$(BIN)/.installed: requirements.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $@

notebooks: $(BIN)/.installed
	$(BIN)/python -m lunarlab.book notebooks --out _build/notebooks

# The student edition lives in student/ (ignored by git, kept by make clean). Writing it again
# refreshes the notebooks as written and keeps the ones the student changed (FORCE=1: back up, replace).
student: $(BIN)/.installed
	$(BIN)/python -m lunarlab.book student --out student $(if $(FORCE),--force)

# JupyterLab on the student edition (FULL=1: the full one), with the venv's python as the python3
# kernel (installed into the venv, which Jupyter prefers over a user's own kernels). Progress bars
# draw as widgets there. LAB_ARGS passes options, e.g. LAB_ARGS="--no-browser --port 8899".
LAB_DIR = $(if $(FULL),_build/notebooks,student)
lab: $(BIN)/.installed
	$(BIN)/python -m lunarlab.book $(if $(FULL),notebooks,student) --out $(LAB_DIR)
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (lunarlab)" >/dev/null
	JUPYTER_PREFER_ENV_PATH=1 $(BIN)/jupyter lab --ServerApp.root_dir=$(LAB_DIR) $(ALLOW_ROOT) $(LAB_ARGS)

# Jupyter refuses to run as root unless told; containers (CI, this course's machines) run as root.
ALLOW_ROOT = $(if $(filter 0,$(shell id -u)),--allow-root)

# Pages written by the build and by nbval keep no progress bars (lunarlab/progress.py).
html nbval nbval-first nbval-rest: export LUNARLAB_PROGRESS := 0

# The -W build (jupyter-book build . -W --keep-going), BOOK_JOBS chapters at a time: Sphinx deals
# the chapters in order into chunks of two (chapters 1-2, 3-4, 5-6, 7-8, appendix and intro, the
# references), four chunks at a time. In a fresh clone chapter 3 trains the expert while 5 and 7
# wait for it (every later chapter needs it); then 4, 5 and 7 train side by side, 6 after 5 and 8
# after 7, each chapter waiting for a model another one is training (the cache's lock).
BOOK_JOBS ?= 4
html: $(BIN)/.installed
	rm -rf _build/extra && $(BIN)/python -m lunarlab.book notebooks --out _build/extra/notebooks
	$(BIN)/python -m lunarlab.book html --jobs $(BOOK_JOBS)

book: html
	@echo
	@echo "The book is built. Open $(CURDIR)/_build/html/index.html in a browser."

# The unit tests in two processes side by side: the student edition of every chapter with
# exercises, graded untouched (in a fresh clone this trains the models of chapters 1-7), and
# all the others. Each prints its output when it ends.
STUDENT_RUN := tests/test_book.py::test_student_edition_runs_to_the_end_and_reports_unattempted
unit: $(BIN)/.installed
	@echo "unit tests: the student edition's run (it trains the models a fresh clone lacks) beside the library's tests"
	$(MAKE) --no-print-directory -j2 --output-sync=target unit-student unit-library

unit-student: $(BIN)/.installed
	$(BIN)/python -m pytest -q -p no:cacheprovider $(STUDENT_RUN)

# At low priority (nice): beside the trainings of `make test` it takes the cores they leave idle.
# Its tiny test builds stay out of a build log (LUNARLAB_BUILD_LOG, see .ci/run).
unit-library: $(BIN)/.installed
	env -u LUNARLAB_BUILD_LOG nice -n 10 $(BIN)/python -m pytest -q tests --ignore=tests/test_browser.py --deselect $(STUDENT_RUN)

# nbval on every chapter; nbval-first on NBVAL_FIRST, nbval-rest on the others (make test runs them apart).
# A cell may wait for a model that another process is training, hence the long cell timeout.
NBVAL_FIRST := book/08-comparison.md
NBVAL := $(BIN)/python -m pytest -q --nbval-lax --nbval-current-env --nbval-cell-timeout=3600 -p no:cacheprovider
CHAPTERS = $$($(BIN)/python -c "from lunarlab.book import ROOT, chapters; print(' '.join(str(p.relative_to(ROOT)) for p in chapters() if str(p.relative_to(ROOT)) not in '$(1)'.split()))")
nbval: $(BIN)/.installed
	$(NBVAL) $(call CHAPTERS,)

nbval-first: $(BIN)/.installed
	$(NBVAL) $(NBVAL_FIRST)

nbval-rest: $(BIN)/.installed
	$(NBVAL) $(call CHAPTERS,$(NBVAL_FIRST))

browser: $(BIN)/.installed
	$(BIN)/python -m pytest -q -rs tests/test_browser.py

# In a fresh clone, first three processes side by side: the student edition's run (chapters 1-7, two
# at a time), nbval on chapter 8, which needs every agent and so starts training the expert at once
# and then builds whatever the student run has not reached yet (each model is built once: a process
# that needs one being built waits for it), and the library's tests at low priority, in the core
# the expert's training leaves (everything else needs the expert). Then nbval on the other chapters
# beside the -W build, both on trained models, and the browser check. Each prints its output when it ends.
test: $(BIN)/.installed
	@echo "the student edition's run, nbval on $(NBVAL_FIRST) and the library's tests, side by side"
	$(MAKE) --no-print-directory -j3 --output-sync=target unit-student nbval-first unit-library
	@echo "nbval on the other chapters and the -W build, side by side"
	$(MAKE) --no-print-directory -j2 --output-sync=target nbval-rest html
	$(MAKE) --no-print-directory browser

clean:
	rm -rf _build

clean-cache: clean
	rm -rf .cache
