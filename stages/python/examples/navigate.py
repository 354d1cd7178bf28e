"""Drive zsnav from Python: one episode step by step with a random policy, then the
evaluator on the whole val split for that policy and, given one, a trained checkpoint.

    PYTHONPATH=build/python python3 stages/python/examples/navigate.py worlds/thor-tiny-s1 \
        [--checkpoint worlds/thor-tiny-s1/baseline.h5.best.h5]
"""
import argparse

import numpy as np

import zsnav


class RandomPolicy:
    """Uniform over the six actions, seeded per episode by the evaluator."""

    def reset(self, seed):
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs, info):
        return int(self.rng.integers(len(zsnav.ACTIONS)))


def sr_of(result):
    row = next(r for r in result["rows"] if r["kind"] == "all" and r["bucket"] == "L>=1")
    return f"SR {row['sr']:.2f} SPL {row['spl']:.2f} over {row['episodes']} episodes"


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("world")
    p.add_argument("--checkpoint", help="a trained checkpoint (zsnav train --out)")
    p.add_argument("--split", default="val")
    a = p.parse_args()

    world = zsnav.World(a.world)
    # Frames only: a world needs no perception stage for these.
    env = zsnav.NavEnv(world, a.split, ["rgb", "depth"])
    policy = RandomPolicy()
    policy.reset(0)
    obs, info = env.reset(seed=0)
    print(f"episode {info['episode']}: find a {info['target']} ({info['kind']}) in {info['scene']}, L* {info['lstar']}")
    while True:
        action = policy(obs, info)
        obs, reward, terminated, truncated, info = env.step(action)
        print(f"  {zsnav.ACTIONS[action]:<11} reward {reward:+.2f}  mean depth {obs['depth'].mean():.2f} m")
        if terminated or truncated:
            print("  success" if info["success"] else "  failure", "after", info["step"], "steps")
            break

    print("random:", sr_of(env.evaluate(RandomPolicy(), seeds=3, name="random")))
    if a.checkpoint:
        # A learned agent reads the perception stages' maps and detections.
        penv = zsnav.NavEnv(world, a.split, ["target"])
        policy = penv.load_policy(a.checkpoint)
        print(f"{policy.model}:", sr_of(penv.evaluate(policy)))


if __name__ == "__main__":
    main()
