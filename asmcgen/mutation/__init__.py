"""Mutation testing of the project's own tests: single-point changes (an operator swapped, a
constant changed, a statement deleted, a sign flipped) made to a copy of the tree, each run
against the tests that cover its file. A mutant the tests do not notice is a behaviour no test
pins down.

- `c_operators`: a small seeded mutator for C and for the C inside Jinja templates;
- `python_operators`: Python mutants from cosmic-ray's operators, plus statement deletion;
- `campaign`: the copy of the tree, the baseline, the sample, the runs and the score.

`python -m asmcgen.mutation` (`make mutate`) runs a campaign; `targets.toml` beside this file
holds the files, the tests that cover each, the staleness checks left out and the threshold.
"""
