"""`PolicyServerLink`: one connection to lerobot's ``PolicyServer``, speaking the protocol of
lerobot's own ``RobotClient`` (``Ready``, ``SendPolicyInstructions`` with a pickled
``RemotePolicyConfig``, ``SendObservations`` with a pickled ``TimedObservation``, ``GetActions``
returning a pickled list of ``TimedAction``).

race asks for a chunk when its executor wants one: every observation it sends is ``must_go``, so
the server never filters it out as "too similar", and ``infer`` waits for that observation's
chunk. Best-of-N sends the same observation N times (the server samples each anew: a diffusion
policy gives N different chunks; a deterministic one, N equal ones).
"""

from __future__ import annotations

import os
import pickle  # nosec: lerobot's protocol; race only unpickles what the server it was pointed at sends
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from racecli.errors import DependencyError, RaceError


class ServerLostError(RaceError):
    """The policy server stopped answering."""


def _grpc():
    try:
        import grpc
        from lerobot.async_inference.helpers import RemotePolicyConfig, TimedObservation
        from lerobot.transport import services_pb2, services_pb2_grpc
        from lerobot.transport.utils import grpc_channel_options, send_bytes_in_chunks
    except ImportError:
        raise DependencyError("grpcio / lerobot's async inference", "robot") from None
    return grpc, RemotePolicyConfig, TimedObservation, services_pb2, services_pb2_grpc, grpc_channel_options, send_bytes_in_chunks


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nothing listens on now."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def spawn_policy_server(port: int, log: str | Path, *, host: str = "127.0.0.1", fps: int = 30,
                        startup_timeout: float = 60.0, env: dict | None = None) -> subprocess.Popen:
    """lerobot's own ``PolicyServer`` in a subprocess (this Python), its output in ``log``, run in
    ``log``'s folder (it writes a ``logs/`` folder where it runs); returns once it accepts
    connections. Raises ``ServerLostError`` (with the end of its output) if it exits or does not
    listen within ``startup_timeout`` s. Tests and benchmarks use it; on an arm, start the server
    as lerobot documents."""
    log = Path(log)
    cmd = [sys.executable, "-m", "lerobot.async_inference.policy_server", f"--host={host}", f"--port={port}",
           f"--fps={fps}", "--inference_latency=0", "--obs_queue_timeout=2"]
    with open(log, "w") as out:
        p = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=log.parent,
                             env={**os.environ, "HF_HUB_OFFLINE": "1", **(env or {})})
    deadline = time.monotonic() + startup_timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((host, port)) == 0:
                return p
        if p.poll() is not None:
            raise ServerLostError(f"the PolicyServer exited ({p.returncode}): {log.read_text()[-2000:]}")
        time.sleep(0.2)
    p.kill()
    raise ServerLostError(f"the PolicyServer did not listen on {host}:{port} within {startup_timeout:g} s")


class PolicyServerLink:
    def __init__(self, address: str, timeout: float = 10.0):
        grpc, self._Remote, self._TimedObs, self._pb2, pb2_grpc, options, self._send_chunks = _grpc()
        self._grpc = grpc
        self.address = address
        self.timeout = float(timeout)
        self.channel = grpc.insecure_channel(address, options(initial_backoff="0.0500s"))
        self.stub = pb2_grpc.AsyncInferenceStub(self.channel)

    def _call(self, what: str, fn, *args, timeout=None):
        try:
            return fn(*args, timeout=timeout or self.timeout)
        except self._grpc.RpcError as exc:
            code = exc.code().name if hasattr(exc, "code") else "error"
            raise ServerLostError(f"the policy server at {self.address} did not answer {what} ({code})") from None

    def start(self, policy_type: str, policy_path: str, lerobot_features: dict, actions_per_chunk: int,
              device: str = "cpu") -> float:
        """Handshake and policy instructions (the server loads the policy); returns the seconds it took."""
        t0 = time.perf_counter()
        try:
            self._grpc.channel_ready_future(self.channel).result(timeout=self.timeout)
        except self._grpc.FutureTimeoutError:
            raise ServerLostError(f"no policy server answers at {self.address} (waited {self.timeout:g} s)") from None
        self._call("Ready", self.stub.Ready, self._pb2.Empty())
        spec = self._Remote(policy_type, str(policy_path), lerobot_features, int(actions_per_chunk), device)
        self._call("SendPolicyInstructions", self.stub.SendPolicyInstructions,
                   self._pb2.PolicySetup(data=pickle.dumps(spec)), timeout=max(self.timeout, 120.0))
        return time.perf_counter() - t0

    def infer(self, raw_observation: dict, timestep: int, n: int = 1, timeout: float | None = None) -> np.ndarray:
        """(n, L, a) action chunks for one observation (the robot's units, ``action_features`` order)."""
        out = []
        for _ in range(n):
            obs = self._TimedObs(timestamp=time.time(), observation=raw_observation, timestep=int(timestep), must_go=True)
            data = pickle.dumps(obs)
            self._call("SendObservations", self.stub.SendObservations,
                       self._send_chunks(data, self._pb2.Observation, log_prefix="[race] observation", silent=True))
            deadline = time.perf_counter() + (timeout or self.timeout)
            while True:
                reply = self._call("GetActions", self.stub.GetActions, self._pb2.Empty())
                if len(reply.data):
                    break
                if time.perf_counter() > deadline:
                    raise ServerLostError(f"the policy server at {self.address} sent no actions within "
                                          f"{timeout or self.timeout:g} s")
            actions = pickle.loads(reply.data)  # nosec: see the module's note
            out.append(np.stack([a.get_action().detach().cpu().numpy().astype(float) for a in actions]))
        L = min(len(a) for a in out)
        return np.stack([a[:L] for a in out])

    def close(self) -> None:
        self.channel.close()
