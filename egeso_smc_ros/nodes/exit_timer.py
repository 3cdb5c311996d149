"""An exit that needs no Python: a POSIX timer whose expiry calls ``_exit(code)`` in C.

A process that was asked to stop must end within its budget even when the middleware's
teardown hangs. Seen here: Fast DDS 2.14 deadlocking in ``destroy_participant``
(``DomainParticipant::set_listener``) against its own discovery thread while peers leave at the
same moment, inside ``rcl_node_fini``, which rclpy calls *holding the GIL*. No Python thread
runs again then, so a Python watchdog (sleep, then ``os._exit``) never gets its turn.

The timer is glibc's ``timer_create`` with ``SIGEV_THREAD``: at expiry glibc starts a thread
that calls the notify function with the timer's ``sigval``. With ``_exit`` as that function and
the exit status as the value, the process ends with that status whatever holds the GIL. (A
``union sigval`` is passed as one integer register on the 64-bit Linux ABIs, so ``_exit``
receives the status as its ``int``.) Where the timer cannot be made (not Linux, no glibc),
:func:`arm_exit_timer` returns False and the caller keeps its Python watchdog alone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

CLOCK_MONOTONIC = 1
SIGEV_THREAD = 2


class _Sigevent(ctypes.Structure):
    """``struct sigevent`` of Linux (64 bytes): value, signo, notify, then the thread variant."""

    _fields_ = [
        ("sigev_value", ctypes.c_void_p),
        ("sigev_signo", ctypes.c_int),
        ("sigev_notify", ctypes.c_int),
        ("sigev_notify_function", ctypes.c_void_p),
        ("sigev_notify_attributes", ctypes.c_void_p),
        ("_pad", ctypes.c_int * 8),
    ]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux") or ctypes.sizeof(ctypes.c_void_p) != 8:
        return None
    for name in (None, ctypes.util.find_library("rt")):  # timer_create moved into libc in 2.34
        try:
            lib = ctypes.CDLL(name, use_errno=True)
            lib.timer_create  # noqa: B018 - the lookup is the check
            lib._exit  # noqa: B018
            return lib
        except (OSError, AttributeError):
            continue
    return None


def arm_exit_timer(seconds: float, code: int) -> bool:
    """End the process with status ``code`` after ``seconds`` (monotonic clock), from C.

    Returns
    -------
    bool
        True once armed; False where this platform has no such timer (nothing armed).
    """
    libc = _libc()
    if libc is None:
        return False
    exit_function = ctypes.cast(libc._exit, ctypes.c_void_p).value
    event = _Sigevent()
    event.sigev_value = ctypes.c_void_p(code & 0xFF)
    event.sigev_notify = SIGEV_THREAD
    event.sigev_notify_function = exit_function
    timer = ctypes.c_void_p()
    if libc.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return False
    whole = int(seconds)
    when = _Itimerspec(_Timespec(0, 0), _Timespec(whole, int((seconds - whole) * 1e9)))
    libc.timer_settime.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
    return libc.timer_settime(timer, 0, ctypes.byref(when), None) == 0
