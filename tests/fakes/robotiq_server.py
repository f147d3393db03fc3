"""A fake Robotiq URCap socket server on 127.0.0.1 (ASCII protocol, one line per request)."""

from __future__ import annotations

import socket
import threading


class FakeRobotiqServer:
    """Answers ``SET``/``GET`` like the URCap. ``mode``: ``"ok"``, ``"malformed"`` (garbage replies to
    GET POS), ``"silent"`` (never answers), ``"nak"`` (answers SET with ``?``) or ``"garbage"`` (answers
    every request with bytes of no protocol and no line end). ``mode`` may be changed while serving."""

    def __init__(self, mode: str = "ok", activation_polls: int = 2, host: str = "127.0.0.1") -> None:
        self.mode = mode
        self.vars = {"ACT": 0, "GTO": 0, "POS": 3, "SPE": 0, "FOR": 0, "STA": 0}
        self.activation_polls = activation_polls
        self.requests: list[str] = []
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind((host, 0))
        self._srv.listen(4)
        self._srv.settimeout(0.1)
        self.port = self._srv.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _reply(self, line: str) -> str | None:
        self.requests.append(line)
        parts = line.split()
        if self.mode == "silent":
            return None
        if self.mode == "garbage":
            return "\x00\xff" * 200
        if len(parts) == 3 and parts[0] == "SET":
            if self.mode == "nak":
                return "?"
            self.vars[parts[1]] = int(parts[2])
            return "ack"
        if len(parts) == 2 and parts[0] == "GET":
            if parts[1] == "STA" and self.vars["ACT"] == 1:
                self.activation_polls -= 1
                self.vars["STA"] = 3 if self.activation_polls <= 0 else 1
            if self.mode == "malformed" and parts[1] == "POS":
                return "PSO xx"
            return f"{parts[1]} {self.vars.get(parts[1], 0)}"
        return "?"

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._handle, args=(conn,), daemon=True).start()

    def _handle(self, conn: socket.socket) -> None:
        buf = b""
        conn.settimeout(0.1)
        with conn:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(1024)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    reply = self._reply(line.decode().strip())
                    if reply is not None:
                        try:
                            end = b"" if self.mode == "garbage" else b"\n"
                            conn.sendall(reply.encode("latin-1") + end)
                        except OSError:
                            return

    def close(self) -> None:
        self._stop.set()
        self._srv.close()
        self._thread.join(timeout=1.0)
