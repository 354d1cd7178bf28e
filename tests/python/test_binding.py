"""The zsnav Python module against the C++ it binds (run by tests/stages/python_test.cc).

Environment: ZSNAV_TEST_WORLD (a perceived tiny world), ZSNAV_TEST_CHECKPOINT (a Baseline
checkpoint of it), ZSNAV_TEST_REFERENCE (zsnav evaluate's JSON of that checkpoint on val, 1 seed).
"""
import json
import os
import unittest

import numpy as np

import zsnav

WORLD = os.environ["ZSNAV_TEST_WORLD"]
CKPT = os.environ["ZSNAV_TEST_CHECKPOINT"]
with open(os.environ["ZSNAV_TEST_REFERENCE"]) as f:
    REFERENCE = json.load(f)


class WorldTest(unittest.TestCase):
    def test_config_scenes_episodes(self):
        w = zsnav.World(WORLD)
        self.assertEqual(w.config["profile"], "tiny")
        self.assertEqual(len(w.scenes("val")), w.config["val_scenes"] * 4)
        eps = w.episodes("val")
        self.assertEqual(len(eps), len(REFERENCE["episode_results"]["kind"]))
        self.assertEqual([e["scene"] for e in eps], REFERENCE["episode_results"]["scene"])
        self.assertEqual({e["kind"] for e in eps}, {"known", "unknown", "unseen"})

    def test_bad_input_names_the_problem(self):
        with self.assertRaisesRegex(RuntimeError, "world.json"):
            zsnav.World("/nonexistent/world")
        w = zsnav.World(WORLD)
        with self.assertRaisesRegex(ValueError, "split"):
            w.scenes("holdout")
        with self.assertRaisesRegex(ValueError, "colour"):
            zsnav.NavEnv(w, "val", ["colour"])


class EnvTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.world = zsnav.World(WORLD)
        cls.env = zsnav.NavEnv(cls.world, "val", ["rgb", "depth", "map", "objects", "target"])

    def test_observations_are_arrays_of_the_world(self):
        obs, info = self.env.reset(seed=1, options={"episode": 0})
        size = self.world.config["image_width"]
        self.assertEqual(obs["rgb"].shape, (size, size, 3))
        self.assertEqual(obs["rgb"].dtype, np.uint8)
        self.assertEqual(obs["depth"].dtype, np.float32)
        self.assertGreater(obs["depth"].max(), 0.0)
        self.assertEqual(obs["map"].ndim, 3)
        self.assertEqual(obs["objects"].ndim, 2)
        self.assertEqual(obs["target"].ndim, 1)
        self.assertEqual(info["episode"], 0)
        self.assertEqual(info["step"], 0)

    def test_oracle_path_succeeds_with_gymnasium_signature(self):
        obs, info = self.env.reset(options={"episode": 3})
        total, steps = 0.0, 0
        while True:
            obs, reward, terminated, truncated, info = self.env.step(self.env.optimal_action())
            total += reward
            steps += 1
            self.assertIsInstance(reward, float)
            if terminated or truncated:
                break
        self.assertTrue(terminated)
        self.assertFalse(truncated)
        self.assertTrue(info["success"])
        self.assertEqual(steps, info["lstar"])
        self.assertAlmostEqual(total, 5.0 - 0.01 * steps, places=4)  # every step pays -0.01, Done too
        with self.assertRaisesRegex(RuntimeError, "reset"):
            self.env.step(0)

    def test_step_limit_truncates(self):
        _, info = self.env.reset(options={"episode": 1})
        for i in range(info["max_steps"]):
            _, _, terminated, truncated, _ = self.env.step(1)  # RotateLeft forever
            self.assertFalse(terminated)
            self.assertEqual(truncated, i + 1 == info["max_steps"])
        with self.assertRaisesRegex(ValueError, "0..5"):
            self.env.reset(options={"episode": 1})
            self.env.step(9)

    def test_reset_seed_is_deterministic(self):
        a = [self.env.reset(seed=7)[1]["episode"] for _ in range(1)] + [self.env.reset()[1]["episode"]]
        b = [self.env.reset(seed=7)[1]["episode"] for _ in range(1)] + [self.env.reset()[1]["episode"]]
        self.assertEqual(a, b)


class EvaluateTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.env = zsnav.NavEnv(zsnav.World(WORLD), "val", ["target"])

    def rows(self, result):
        return [(r["kind"], r["bucket"], r["sr"], r["spl"], r["episodes"]) for r in result["rows"]]

    def test_checkpoint_scores_what_zsnav_evaluate_prints(self):
        policy = self.env.load_policy(CKPT)
        self.assertEqual(policy.model, "baseline")
        self.assertEqual(self.rows(self.env.evaluate(policy)), self.rows(REFERENCE))

    def test_python_policy_through_the_evaluator(self):
        # The same checkpoint called from Python, one step at a time: the same episodes.
        policy = self.env.load_policy(CKPT)

        class Wrapped:
            def reset(self, seed):
                policy.reset(seed)

            def __call__(self, obs, info):
                return policy(obs, info)

        self.assertEqual(self.rows(self.env.evaluate(Wrapped())), self.rows(REFERENCE))

    def test_random_python_policy(self):
        class Random:
            def reset(self, seed):
                self.rng = np.random.default_rng(seed)

            def __call__(self, obs, info):
                return int(self.rng.integers(6))

        r = self.env.evaluate(Random(), seeds=2, name="numpy-random")
        self.assertEqual(r["agent"], "numpy-random")
        self.assertEqual(len(r["episode_results"]["success"]), 2)
        overall = [x for x in r["rows"] if x["kind"] == "all" and x["bucket"] == "L>=1"][0]
        self.assertLess(overall["sr"], 30.0)
        with self.assertRaisesRegex(ValueError, "0..5"):
            self.env.evaluate(lambda obs, info: 7)


def plain(v):
    """An h5py attribute as the Python value read_artifact gives."""
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray) and v.ndim > 0:
        return v.tolist() if v.dtype.kind in "OSU" else v
    return v.item() if hasattr(v, "item") else v


class ArtifactTest(unittest.TestCase):
    def test_every_dataset_matches_h5py(self):
        try:
            import h5py
        except ImportError:
            self.skipTest("h5py not installed")
        scene = zsnav.World(WORLD).scenes("val")[0]
        for path in [f"{WORLD}/graph/{scene}.h5", f"{WORLD}/buffers/{scene}.h5", f"{WORLD}/episodes.h5", CKPT]:
            a = zsnav.read_artifact(path)
            self.assertTrue(a["datasets"], path)
            with h5py.File(path, "r") as f:
                names = []
                f.visititems(lambda n, o: names.append("/" + n) if isinstance(o, h5py.Dataset) else None)
                self.assertEqual(sorted(a["datasets"]), sorted(names), path)
                for n in names:
                    ours, theirs = a["datasets"][n], f[n][()]
                    if isinstance(ours, np.ndarray) and theirs.dtype != np.float16:
                        np.testing.assert_array_equal(ours, theirs, err_msg=f"{path}:{n}")
                for k, v in f.attrs.items():
                    self.assertEqual(a["attrs"][k], plain(v), f"{path}@{k}")
        with self.assertRaisesRegex(RuntimeError, "not an HDF5"):
            zsnav.read_artifact(f"{WORLD}/world.json")


if __name__ == "__main__":
    unittest.main(verbosity=2)
