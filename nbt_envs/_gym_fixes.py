"""A fix of Gymnasium's passive env checker, applied once when :mod:`nbt_envs` is imported.

``gymnasium.wrappers.PassiveEnvChecker`` (which ``gym.make`` adds unless
``disable_env_checker=True``) marks its first ``reset`` as checked *before* running it.
When that first reset raises (a refused option, say), the checker keeps no reset data,
and the first ``step`` after a later good reset runs the env's step and then fails inside
the checker (``TypeError: cannot unpack non-iterable NoneType``): the touch ran, the
caller never got its result, and a vector env's worker is lost. The fix: a first reset
that raises leaves the checker unchecked, so the next reset is the checked one. Nothing
else changes, for any env; where Gymnasium already behaves so, the fix changes nothing.
"""

from __future__ import annotations

from gymnasium.wrappers import PassiveEnvChecker

_MARK = "_nbt_envs_first_reset_fix"


def apply() -> None:
    """Install the fix (idempotent)."""
    original = PassiveEnvChecker.reset
    if getattr(original, _MARK, False):
        return

    def reset(self, *, seed=None, options=None):
        first = self.checked_reset is False
        try:
            return original(self, seed=seed, options=options)
        except BaseException:
            if first:
                self.checked_reset = False     # the refused reset was not a checked one
            raise

    reset.__doc__ = original.__doc__
    setattr(reset, _MARK, True)
    PassiveEnvChecker.reset = reset
