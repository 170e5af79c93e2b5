"""The Python side of the `envs` Gymnasium bridge (protocol 1).

One Gymnasium environment behind a line-based JSON protocol: one request per
line on stdin, one reply per line on the protocol channel (the original
stdout). Everything else that Python or C code prints goes to stderr, so it
cannot corrupt the channel.

Requests and replies (every reply carries "ok"; failures carry "error", a
kind, and "message"):

    (on start)                            {"ok", "hello", "protocol", "python", "gymnasium", "numpy"}
    {"cmd": "make", "id", "kwargs"}       {"ok", "action_low", "action_high", "obs_low", "obs_high",
                                           "state_kind", "state_dim", "dt"}
    {"cmd": "reset", "seed"}              {"ok", "obs", "state"}
    {"cmd": "reset_to", "state"}          {"ok", "obs", "state"}
    {"cmd": "step", "action"}             {"ok", "obs", "reward", "terminated", "truncated", "state"}
    {"cmd": "close"}                      {"ok"}, then the process exits

Numbers travel as JSON numbers (repr: exact float64 round trips), except
non-finite ones, which travel as the strings "NaN", "Infinity", "-Infinity".
"""

import json
import math
import os
import platform
import re
import sys

PROTOCOL = 1


def encode(values):
    """A flat list of floats, non-finite ones as strings."""
    out = []
    for x in values:
        x = float(x)
        if math.isfinite(x):
            out.append(x)
        elif math.isnan(x):
            out.append("NaN")
        else:
            out.append("Infinity" if x > 0 else "-Infinity")
    return out


class Failure(Exception):
    """A failure with a kind the Rust side maps to an error variant."""

    def __init__(self, kind, message, **extra):
        super().__init__(message)
        self.reply = {"ok": False, "error": kind, "message": message, **extra}


def missing_module(name, message, install=None):
    if install is None:
        found = re.search(r"pip install [^`)\n]+", message)
        install = found.group(0).strip().rstrip(".") if found else "pip install " + name
    return Failure("missing_module", message, module=name, install=install)


class Bridge:
    def __init__(self, gym, np):
        self.gym = gym
        self.np = np
        self.env = None
        self.kind = None

    def handle(self, request):
        cmd = request.get("cmd")
        if cmd == "make":
            return self.make(request["id"], request.get("kwargs") or {})
        if cmd == "close":
            if self.env is not None:
                self.env.close()
            return {"ok": True}
        if self.env is None:
            raise Failure("protocol", "no environment: send make first")
        if cmd == "reset":
            obs, _ = self.env.reset(seed=int(request["seed"]))
            return {"ok": True, "obs": self.flat(obs), "state": self.state()}
        if cmd == "reset_to":
            return self.reset_to(request["state"])
        if cmd == "step":
            action = self.np.asarray(request["action"], dtype=self.np.float64)
            action = action.reshape(self.env.action_space.shape)
            obs, reward, terminated, truncated, _ = self.env.step(action)
            return {
                "ok": True,
                "obs": self.flat(obs),
                "reward": encode([reward])[0],
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "state": self.state(),
            }
        raise Failure("protocol", "unknown command %r" % (cmd,))

    def make(self, env_id, kwargs):
        gym = self.gym
        try:
            env = gym.make(env_id, **kwargs)
        except gym.error.DependencyNotInstalled as e:
            cause = e.__cause__ or e.__context__
            name = getattr(cause, "name", None) or "a dependency of " + env_id
            raise missing_module(name, str(e))
        except gym.error.UnregisteredEnv as e:
            raise Failure("unknown_env", str(e))
        except ModuleNotFoundError as e:
            # "module:Env-v0" whose module does not exist: an unknown id.
            prefix = env_id.split(":")[0] if ":" in env_id else None
            if prefix and (e.name == prefix or (e.name is None and repr(prefix) in str(e))):
                raise Failure("unknown_env", str(e))
            raise missing_module(e.name or "?", str(e))
        for what, space in (("action", env.action_space), ("observation", env.observation_space)):
            if not isinstance(space, gym.spaces.Box):
                env.close()
                raise Failure("unsupported", "the %s space is %s, not a Box" % (what, space))
        self.env = env
        u = env.unwrapped
        # One reset to learn the state's kind and size (classic-control
        # states exist only after a reset); the next reset(seed) reseeds.
        obs, _ = env.reset(seed=0)
        if hasattr(u, "set_state") and hasattr(u, "model") and hasattr(u, "data"):
            self.kind = "mujoco"
        elif getattr(u, "state", None) is not None:
            self.kind = "attribute"
        else:
            self.kind = "observation"
        state = self.state()
        flat = lambda space, end: encode(self.np.asarray(getattr(space, end), dtype=self.np.float64).ravel())
        return {
            "ok": True,
            "action_low": flat(env.action_space, "low"),
            "action_high": flat(env.action_space, "high"),
            "obs_low": flat(env.observation_space, "low"),
            "obs_high": flat(env.observation_space, "high"),
            "state_kind": self.kind,
            "state_dim": len(state) if state is not None else len(self.flat(obs)),
            "dt": float(getattr(u, "dt", 1.0)),
        }

    def reset_to(self, state):
        np = self.np
        u = self.env.unwrapped
        self.env.reset()
        if self.kind == "mujoco":
            nq = u.model.nq
            state = np.asarray(state, dtype=np.float64)
            u.set_state(state[:nq], state[nq:])
            obs = u._get_obs()
        elif self.kind == "attribute":
            current = np.asarray(u.state)
            u.state = np.array(state, dtype=current.dtype).reshape(current.shape)
            if hasattr(u, "_get_obs"):
                obs = u._get_obs()
            else:
                obs = np.array(u.state, dtype=self.env.observation_space.dtype)
        else:
            raise Failure("unsupported", "the environment's state cannot be set (no set_state, no state attribute)")
        return {"ok": True, "obs": self.flat(obs), "state": self.state()}

    def state(self):
        u = self.env.unwrapped
        if self.kind == "mujoco":
            return encode(list(u.data.qpos) + list(u.data.qvel))
        if self.kind == "attribute":
            return encode(self.np.asarray(u.state, dtype=self.np.float64).ravel())
        return None

    def flat(self, obs):
        return encode(self.np.asarray(obs, dtype=self.np.float64).ravel())


def main():
    # Keep the protocol channel to ourselves: fd 1 (and sys.stdout) now go
    # to stderr, the channel is a private copy of the original stdout.
    channel = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    def send(reply):
        try:
            line = json.dumps(reply, allow_nan=False)
        except (TypeError, ValueError) as e:
            line = json.dumps({"ok": False, "error": "exception", "message": "unencodable reply: %s" % e})
        channel.write(line + "\n")
        channel.flush()

    try:
        import numpy as np
    except ImportError as e:
        send(missing_module(e.name or "numpy", str(e), "pip install gymnasium").reply)
        return
    try:
        import gymnasium as gym
    except ImportError as e:
        send(missing_module(e.name or "gymnasium", str(e), "pip install gymnasium").reply)
        return
    send({
        "ok": True,
        "hello": "pilco-gymnasium-bridge",
        "protocol": PROTOCOL,
        "python": platform.python_version(),
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
    })
    bridge = Bridge(gym, np)
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        cmd = None
        try:
            request = json.loads(line)
            cmd = request.get("cmd")
            reply = bridge.handle(request)
        except Failure as f:
            reply = f.reply
        except Exception as e:
            reply = {"ok": False, "error": "exception", "message": "%s: %s" % (type(e).__name__, e)}
        send(reply)
        if cmd == "close":
            break


main()
