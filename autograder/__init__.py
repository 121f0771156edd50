"""Hidden tests and isolated grading of the labkit notebooks (instructor-only).

See ``autograder/README.md``. Entry points: ``python -m autograder grade``,
``python -m autograder build-fixtures``, and :func:`autograder.nbgrader_hook.grade`
for nbgrader's autograded cells. Importing this package loads nothing heavy
(the sandboxed worker imports it too).
"""
