"""``python -m baselines.zoo [rl_zoo3.train arguments]``: RL Zoo's trainer with
MaskablePPO registered as ``ppo_mask`` (rl_zoo3 2.9 does not list it), for
``-conf baselines/zoo/ppo_mask.yml``. Needs ``pip install rl_zoo3``."""

import sys


def main() -> None:
    try:
        import rl_zoo3.train
        import rl_zoo3.utils
    except ImportError:
        sys.exit("python -m baselines.zoo needs RL Zoo: pip install rl_zoo3")
    from sb3_contrib import MaskablePPO

    rl_zoo3.utils.ALGOS.setdefault("ppo_mask", MaskablePPO)
    rl_zoo3.train.ALGOS = rl_zoo3.utils.ALGOS
    rl_zoo3.train.train()


if __name__ == "__main__":
    main()
