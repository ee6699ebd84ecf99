# The course's commands. Each target creates the virtual environment first if
# it is missing (or older than requirements.txt / pyproject.toml).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
export OMP_NUM_THREADS := 1
export PYTHONHASHSEED := 0
export SDL_VIDEODRIVER := dummy
unexport MPLBACKEND

.PHONY: book test unit nbval html browser notebooks student clean clean-cache help

help:
	@echo "make book      set up, then build the HTML book into _build/html"
	@echo "make test      set up, then unit tests, nbval on every chapter, the -W build and the browser check"
	@echo "make notebooks every chapter as an .ipynb in _build/notebooks"
	@echo "make student   the student edition (solutions removed) in _build/student"
	@echo "make clean     remove _build (keeps trained models); make clean-cache removes those too"

$(BIN)/.installed: requirements.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $@

notebooks: $(BIN)/.installed
	$(BIN)/python -m lunarlab.book notebooks --out _build/notebooks

student: $(BIN)/.installed
	$(BIN)/python -m lunarlab.book student --out _build/student

html: $(BIN)/.installed
	rm -rf _build/extra && $(BIN)/python -m lunarlab.book notebooks --out _build/extra/notebooks
	$(BIN)/jupyter-book build . -W --keep-going

book: html
	@echo
	@echo "The book is built. Open $(CURDIR)/_build/html/index.html in a browser."

unit: $(BIN)/.installed
	$(BIN)/python -m pytest -q tests --ignore=tests/test_browser.py

nbval: $(BIN)/.installed
	$(BIN)/python -m pytest -q --nbval-lax --nbval-current-env --nbval-cell-timeout=1800 -p no:cacheprovider $$($(BIN)/python -c "from lunarlab.book import chapters; print(' '.join(str(p) for p in chapters()))")

browser: $(BIN)/.installed
	$(BIN)/python -m pytest -q -rs tests/test_browser.py

test: unit nbval html browser

clean:
	rm -rf _build

clean-cache: clean
	rm -rf .cache
