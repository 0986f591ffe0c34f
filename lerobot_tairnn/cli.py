"""Command-line parsing shared by lerobot-tairnn-record and lerobot-tairnn-eval."""

from collections.abc import Sequence

import draccus
from draccus.utils import ParsingError


class ConfigError(ValueError):
    """A setting that cannot work; the message names the flag and the fix."""


def parse_config[Config](config_class: type[Config], argv: Sequence[str] | None, prog: str) -> Config:
    """`draccus.parse`, with a setting the config refuses reported as one line naming the flag.

    draccus wraps the ValueError a config's __post_init__ raises in a ParsingError whose own message says only
    that the class could not be instantiated, so the user saw a traceback with the named problem buried in
    the chained cause. A value of the wrong type (DecodingError) names its field and is shown as it is.
    """
    try:
        return draccus.parse(config_class=config_class, args=argv)
    except ParsingError as err:  # a DecodingError (a subclass) names its field itself: shown as it is
        cause: BaseException = err
        while type(cause) is ParsingError and cause.__cause__ is not None:
            cause = cause.__cause__
        raise SystemExit(f"{prog}: {' '.join(str(cause).split())}") from None
