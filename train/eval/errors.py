"""The evaluation's error: bad input to ``fgeqa eval`` (names the file and field). Its own module,
below the evaluation and the policies it loads (``remote``), so that neither imports the other for it."""


class EvalError(ValueError):
    pass
