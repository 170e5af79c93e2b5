"""Model-free baselines of the thesis's Figure 4-5: SAC and TD3 on
Gymnasium's MountainCarContinuous-v0, trained with Stable-Baselines3 and the
RL Zoo's tuned hyperparameters for that environment (the thesis took agents
the Zoo had trained with them).

Called by `cargo xtask reproduce mc-baselines`; writes one JSON file:

    {"algo", "seed", "steps", "hyperparameters", "train_seconds",
     "versions", "positions", "velocities", "actions" (one row per position),
     "returns", "terminated", "episode_steps"}

`actions` is the deterministic policy's action on the grid; `returns` etc.
are `--episodes` evaluation episodes (deterministic actions) from the
environment's own reset, seeded `seed * 1000 + k`.

Usage: python sb3_baselines.py --algo sac|td3 --steps N --seed S
           --episodes E --grid NX NY --positions LO HI --velocities LO HI
           --out FILE

The grid's ranges and cell counts come from the caller (the xtask's
policy-map grid), so the maps line up with DKL-PILCO's cell for cell.
"""

import argparse
import json
import sys
import time

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

ENV_ID = "MountainCarContinuous-v0"

def sac_settings():
    """The RL Zoo's SAC hyperparameters for MountainCarContinuous-v0
    (50 000 steps; gSDE exploration, fixed entropy coefficient)."""
    return {
        "learning_rate": 3e-4,
        "buffer_size": 50_000,
        "batch_size": 512,
        "ent_coef": 0.1,
        "train_freq": 32,
        "gradient_steps": 32,
        "gamma": 0.9999,
        "tau": 0.01,
        "learning_starts": 0,
        "use_sde": True,
        "policy_kwargs": {"log_std_init": -3.67, "net_arch": [64, 64]},
    }


def td3_settings():
    """The RL Zoo's TD3 hyperparameters for MountainCarContinuous-v0
    (300 000 steps; Ornstein-Uhlenbeck action noise of std 0.5, the library's
    defaults otherwise)."""
    return {"noise_type": "ornstein-uhlenbeck", "noise_std": 0.5}


def build(algo, env, seed):
    """The untrained agent and the settings it was built with."""
    if algo == "sac":
        settings = sac_settings()
        return SAC("MlpPolicy", env, seed=seed, device="cpu", **settings), settings
    settings = td3_settings()
    noise = OrnsteinUhlenbeckActionNoise(
        mean=np.zeros(1), sigma=settings["noise_std"] * np.ones(1)
    )
    return TD3("MlpPolicy", env, action_noise=noise, seed=seed, device="cpu"), settings


def centres(lo, hi, n):
    """Cell centres of n cells over [lo, hi] (as the xtask's grid_centres)."""
    return [lo + (hi - lo) * (i + 0.5) / n for i in range(n)]


def policy_map(model, positions, velocities):
    """The deterministic action at every grid point, one row per position."""
    obs = np.array([[p, v] for p in positions for v in velocities], dtype=np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    actions = np.clip(actions[:, 0], -1.0, 1.0)
    ny = len(velocities)
    return [actions[i * ny:(i + 1) * ny].astype(float).tolist() for i in range(len(positions))]


def evaluate(model, episodes, seed):
    """Returns, goal flags and lengths of `episodes` deterministic episodes."""
    env = gym.make(ENV_ID)
    returns, terminated, lengths = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed * 1000 + k)
        total, steps, done, ended = 0.0, 0, False, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, ended, truncated, _ = env.step(action)
            total += float(reward)
            steps += 1
            done = ended or truncated
        returns.append(total)
        terminated.append(bool(ended))
        lengths.append(steps)
    env.close()
    return returns, terminated, lengths


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=["sac", "td3"], required=True)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--grid", type=int, nargs=2, default=[120, 90])
    parser.add_argument("--positions", type=float, nargs=2, required=True, metavar=("LO", "HI"))
    parser.add_argument("--velocities", type=float, nargs=2, required=True, metavar=("LO", "HI"))
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    if args.steps < 1 or args.episodes < 1 or min(args.grid) < 1:
        parser.error("--steps, --episodes and --grid must be positive")

    # One thread: the runs are repeatable, and the caller runs its own work
    # on the other core.
    torch.set_num_threads(1)
    env = gym.make(ENV_ID)
    model, settings = build(args.algo, env, args.seed)
    start = time.time()
    model.learn(total_timesteps=args.steps)
    train_seconds = time.time() - start

    positions = centres(*args.positions, args.grid[0])
    velocities = centres(*args.velocities, args.grid[1])
    returns, terminated, lengths = evaluate(model, args.episodes, args.seed)
    out = {
        "algo": args.algo,
        "seed": args.seed,
        "steps": args.steps,
        "hyperparameters": settings,
        "train_seconds": train_seconds,
        "versions": {
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "gymnasium": gym.__version__,
            "numpy": np.__version__,
        },
        "positions": positions,
        "velocities": velocities,
        "actions": policy_map(model, positions, velocities),
        "returns": returns,
        "terminated": terminated,
        "episode_steps": lengths,
    }
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main(sys.argv[1:])
