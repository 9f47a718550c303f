"""The connection to the arm: Kortex sessions, requests, loss and reconnection.

A session per `Gen3Config` (``CreateSessionInfo``, timeouts in ms). A router error or a
client-side failure (``KClientException``, ``OSError``) marks the connection lost; the next
call rebuilds transport, router, session and clients (``reconnect_attempts`` tries,
doubling backoff), stops the arm and drops the motion; the next motion query then raises
`ConnectionLostError`. A refused request (``KServerException``) is a PlatformError.

Action notifications (``OnNotificationActionTopic``) and router errors arrive on the
router's thread: they are only queued or flagged there, for the platform's next query.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from executive.gen3.config import Gen3Config
from executive.gen3.kortex import KortexModules
from executive.platform import PlatformError

N_JOINTS = 7

ActionEvent = tuple[float, int, int | None, int, int | None]
"""A queued action notification: stamp [s], action event, action type, abort details and
action identifier (type and identifier None when the notification has no handle)."""


class ConnectionLostError(PlatformError):
    """The connection to the arm was lost (and, if the message says so, rebuilt)."""


@dataclass
class _Link:
    """One connection: transports, routers, sessions, clients and the subscription."""

    transport: Any
    router: Any
    session: Any | None = None
    udp_transport: Any | None = None
    udp_router: Any | None = None
    udp_session: Any | None = None
    base: Any | None = None
    cyclic: Any | None = None
    handle: Any | None = None


def describe(exc: BaseException) -> str:
    """A Kortex exception as text (its ``str`` can itself fail on some versions)."""
    try:
        text = str(exc)
    except Exception:  # noqa: BLE001 - a known kortex_api defect
        text = ""
    if text:
        return f"{type(exc).__name__}: {text}"
    parts = [type(exc).__name__]
    for getter in ("get_error_code", "get_error_sub_code"):
        fn = getattr(exc, getter, None)
        if fn is not None:
            try:
                parts.append(f"{getter[4:]}={fn()}")
            except Exception:  # noqa: BLE001
                pass
    return " ".join(parts)


class KortexLink:
    """The connection to one arm, rebuilt on loss (see the module docstring).

    Not thread-safe by itself: the platform calls it under its lock, except for the
    ``*_unlocked`` requests and the router's callbacks.

    Parameters
    ----------
    kortex
        The ``kortex_api`` modules (or a stand-in).
    config
        Address, credentials, timeouts and reconnection settings.
    clock, sleep
        Time source [s] (stamps the notifications) and wait (the reconnection backoff).
    motion_active
        Whether a motion runs now: a connection lost during one is reported as a fault
        once rebuilt.
    before_reconnect
        Called before a lost connection is released and rebuilt (the platform detaches its
        stream there).
    after_reconnect
        Called once a connection is rebuilt and the arm told to stop, with the
        `ConnectionLostError` to report when a motion was dropped, else None.

    Attributes
    ----------
    events
        Action notifications not yet processed, oldest first.
    lost
        True from a router error or a failed request until the connection is rebuilt.
    closed
        True once `close` ran: every request is then refused.
    reconnects
        How many times the connection was rebuilt.
    """

    def __init__(
        self,
        kortex: KortexModules,
        config: Gen3Config,
        clock: Callable[[], float],
        sleep: Callable[[float], None],
        motion_active: Callable[[], bool],
        before_reconnect: Callable[[], None],
        after_reconnect: Callable[[ConnectionLostError | None], None],
    ) -> None:
        self._k = kortex
        self.config = config
        self._clock = clock
        self._sleep = sleep
        self._motion_active = motion_active
        self._before_reconnect = before_reconnect
        self._after_reconnect = after_reconnect
        self.events: collections.deque[ActionEvent] = collections.deque()
        self._link: _Link | None = None
        self.lost = False
        self._lost_reason = ""
        self._motion_at_loss = False
        self.closed = False
        self.reconnects = 0

    def connect(self) -> None:
        """Open the first connection.

        Raises
        ------
        PlatformError
            When the arm cannot be reached or is not a 7-DoF arm.
        """
        cfg = self.config
        try:
            self._link = self._open_link()
        except PlatformError:
            raise
        except Exception as exc:
            raise PlatformError(f"cannot connect to the Gen3 at {cfg.robot_ip}:"
                                f"{cfg.port}: {describe(exc)}") from exc

    def _session_info(self) -> Any:
        info = self._k.Session_pb2.CreateSessionInfo()
        info.username = self.config.username
        info.password = self.config.password
        info.session_inactivity_timeout = self.config.session_inactivity_timeout_ms
        info.connection_inactivity_timeout = self.config.connection_inactivity_timeout_ms
        return info

    def _open_link(self) -> _Link:
        k, cfg = self._k, self.config
        transport = k.TCPTransport()
        link = _Link(transport, k.RouterClient(transport, self._on_router_error))
        try:
            transport.connect(cfg.robot_ip, cfg.port)
            link.session = k.SessionManager(link.router)
            link.session.CreateSession(self._session_info())
            if cfg.feedback_over_udp:
                link.udp_transport = k.UDPTransport()
                link.udp_router = k.RouterClient(link.udp_transport, self._on_router_error)
                link.udp_transport.connect(cfg.robot_ip, cfg.udp_port)
                link.udp_session = k.SessionManager(link.udp_router)
                link.udp_session.CreateSession(self._session_info())
                link.cyclic = k.BaseCyclicClient(link.udp_router)
            else:
                link.cyclic = k.BaseCyclicClient(link.router)
            link.base = k.BaseClient(link.router)
            count = int(link.base.GetActuatorCount().count)
            if count != N_JOINTS:
                raise PlatformError(f"the arm at {cfg.robot_ip} has {count} actuators; this "
                                    f"platform drives the 7-DoF Gen3")
            mode = k.Base_pb2.ServoingModeInformation()
            mode.servoing_mode = k.Base_pb2.SINGLE_LEVEL_SERVOING  # high-level control
            link.base.SetServoingMode(mode)
            link.handle = link.base.OnNotificationActionTopic(
                self._on_action, k.Base_pb2.NotificationOptions())
        except BaseException:
            self._close_link(link)
            raise
        return link

    def _close_link(self, link: _Link) -> None:
        """Release a connection, best effort: it may be half built or already dead."""
        options = self._k.RouterClientSendOptions()
        options.timeout_ms = int(self.config.close_timeout * 1000)
        steps: list[tuple[Any, str, tuple[Any, ...]]] = []
        if link.base is not None and link.handle is not None:
            steps.append((link.base, "Unsubscribe", (link.handle,)))
        for session, router, transport in ((link.udp_session, link.udp_router,
                                            link.udp_transport),
                                           (link.session, link.router, link.transport)):
            if session is not None:
                steps.append((session, "CloseSession", (options,)))
            if router is not None:
                steps.append((router, "SetActivationStatus", (False,)))
            if transport is not None:
                steps.append((transport, "disconnect", ()))
        for target, method, args in steps:
            try:
                getattr(target, method)(*args)
            except Exception:  # noqa: BLE001 - closing what may be gone already
                pass

    def _on_router_error(self, exc: Any) -> None:
        # the router's thread: flag only, the next call rebuilds the connection
        self._mark_lost(f"router error: {describe(exc)}")

    def _on_action(self, notification: Any) -> None:
        # the router's thread: never take the platform lock here (a call waiting for its
        # reply on this thread would deadlock); queue it for the next query
        handle = getattr(notification, "handle", None)
        self.events.append((
            self._clock(),
            int(getattr(notification, "action_event", 0)),
            None if handle is None else int(getattr(handle, "action_type", 0)),
            int(getattr(notification, "abort_details", 0)),
            None if handle is None else int(getattr(handle, "identifier", 0)),
        ))

    def _mark_lost(self, reason: str) -> None:
        if not self.lost:
            self._lost_reason = reason
        self.lost = True
        self._motion_at_loss = self._motion_at_loss or self._motion_active()

    def _connected(self, reconnect: bool = True) -> _Link:
        if self.closed:
            raise PlatformError("the Gen3 platform is closed")
        if self._link is not None and not self.lost:
            return self._link
        if not reconnect:
            raise ConnectionLostError(f"connection to the arm lost ({self._lost_reason})")
        return self._reconnect()

    def _reconnect(self) -> _Link:
        cfg = self.config
        reason = self._lost_reason or "no connection"
        moving = self._motion_at_loss or self._motion_active()
        self._before_reconnect()
        if self._link is not None:
            self._close_link(self._link)
            self._link = None
        last = "no attempt made"
        for attempt in range(cfg.reconnect_attempts):
            if attempt:
                self._sleep(min(cfg.reconnect_backoff * 2 ** (attempt - 1),
                                cfg.reconnect_backoff_max))
            try:
                link = self._open_link()
            except Exception as exc:  # noqa: BLE001 - every failure is retried
                last = describe(exc)
                continue
            self._link, self.lost = link, False
            self.reconnects += 1
            # never carry on by itself: stop the arm and forget the motion
            try:
                assert link.base is not None
                link.base.Stop()
            except Exception:  # noqa: BLE001 - the arm is stopped by its own timeout too
                pass
            self._motion_at_loss = False
            self.events.clear()
            fault = None
            if moving:
                fault = ConnectionLostError(
                    f"connection to the arm lost ({reason}); reconnected after "
                    f"{attempt + 1} attempt(s); motion dropped: the arm was stopped and "
                    f"nothing resumes by itself")
            self._after_reconnect(fault)
            return link
        raise ConnectionLostError(
            f"connection to the arm lost ({reason}); {cfg.reconnect_attempts} reconnect "
            f"attempt(s) failed (last: {last})")

    def call(self, what: str, method: str, *args: Any, service: str = "base",
             reconnect: bool = True) -> Any:
        """One Kortex request, with the connection handling of the module docstring.

        Parameters
        ----------
        what
            The request in words, for the error messages.
        method, args
            The client method and its arguments.
        service
            "base" (``BaseClient``) or "cyclic" (``BaseCyclicClient``).
        reconnect
            False: a lost connection raises `ConnectionLostError` instead of being rebuilt.

        Raises
        ------
        PlatformError
            The arm refused the request, or the platform is closed.
        ConnectionLostError
            The request failed on the client side (the connection is then marked lost), or
            the connection is lost and could not (or may not) be rebuilt.
        """
        link = self._connected(reconnect)
        target = link.base if service == "base" else link.cyclic
        try:
            return getattr(target, method)(*args)
        except self._k.KServerException as exc:
            raise PlatformError(f"the arm refused {what}: {describe(exc)}") from exc
        except (self._k.KClientException, OSError, RuntimeError) as exc:
            self._mark_lost(f"{what} failed: {describe(exc)}")
            raise ConnectionLostError(
                f"connection to the arm lost during {what} ({describe(exc)}); the next "
                f"call reconnects") from exc

    def stop_unlocked(self) -> None:
        """Base.Stop without the platform lock (the loop may hold it, hung in a call)."""
        link = self._link
        if link is None or link.base is None:
            return
        try:
            link.base.Stop()
        except Exception:  # noqa: BLE001 - nothing more to do from a watchdog
            pass

    def emergency_stop_unlocked(self) -> bool:
        """``Base.ApplyEmergencyStop`` without the platform lock or a reconnection; False
        when it could not be sent (no live connection, or the request failed)."""
        link = self._link
        if link is not None and link.base is not None and not self.lost:
            try:
                link.base.ApplyEmergencyStop()
                return True
            except Exception:  # noqa: BLE001 - the caller retries, with the reconnection
                return False
        return False

    def close(self, stop_arm: bool) -> None:
        """Unsubscribe, close the sessions and the transports; with ``stop_arm``, first a
        best-effort ``Base.Stop`` on a live connection. Every later request is refused."""
        link, self._link = self._link, None
        self.closed = True
        if link is not None:
            if stop_arm and not self.lost and link.base is not None:
                try:
                    link.base.Stop()
                except Exception:  # noqa: BLE001 - closing anyway
                    pass
            self._close_link(link)


__all__ = ["N_JOINTS", "ActionEvent", "ConnectionLostError", "KortexLink", "describe"]
