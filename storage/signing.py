"""The user's Ed25519 signing key for the audit log, and the public keys the user trusts.

Files (under :func:`sketchanim.storage.paths.data_dir`)::

    <data dir>/keys/                   folder, mode 0700, owned by the user
    <data dir>/keys/audit-ed25519.pem  this user's private key (PKCS#8 PEM, unencrypted), 0600
    <data dir>/keys/trusted/*.pub      public keys of other people whose entries verify

The private key is made on first use (:func:`load_or_create_key`): the folder is created 0700,
the key is written to a temporary file created with ``O_EXCL`` and mode 0600, fsynced, then
linked into place without replacing a key another process made meanwhile (the folder is fsynced
after). On POSIX a key file or ``keys`` folder that is a symbolic link, is not owned by the user
running the program, or can be read or written by group or others is refused with one line
(:class:`SigningError`); so is a ``trusted`` folder or ``.pub`` file that is a link, owned by
someone else, or writable by group or others (anyone who can add a file there could make their
own key trusted).

A ``.pub`` file holds one public key, either

- the base64 of the 32 raw public-key bytes on one line (what an audit entry's ``key`` field
  holds, and what :func:`public_key_text` gives): copy that value into ``trusted/<name>.pub``
  to trust the person who signed the entry; or
- a PEM ``-----BEGIN PUBLIC KEY-----`` block (SubjectPublicKeyInfo of an Ed25519 key).

Blank lines and lines starting with ``#`` are ignored in the base64 form.

A key's fingerprint (:func:`fingerprint`) is ``"ed25519:"`` followed by the first 32 hex digits
(128 bits) of the sha256 of the 32 raw public-key bytes.

Public API::

    load_or_create_key() -> Ed25519PrivateKey
    load_key() -> Ed25519PrivateKey | None           # never creates one
    key_path() -> Path, keys_dir() -> Path, trusted_dir() -> Path
    public_key_bytes(key) -> bytes                   # 32 raw bytes
    public_key_text(key_or_bytes) -> str             # base64 of them
    fingerprint(public_bytes) -> str                 # "ed25519:<32 hex>"
    key_fingerprint(*, create=True) -> str | None    # this user's key
    sign(key, data) -> str                           # base64 of the 64-byte signature
    verify_signature(public_bytes, data, sig) -> bool
    trusted_keys(*, own=True) -> dict[fingerprint, public bytes]
    SigningError
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import os
import stat
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from .atomic import fsync_dir
from .paths import data_dir

__all__ = [
    "KEY_NAME",
    "SigningError",
    "fingerprint",
    "key_fingerprint",
    "key_path",
    "keys_dir",
    "load_key",
    "load_or_create_key",
    "public_key_bytes",
    "public_key_text",
    "sign",
    "trusted_dir",
    "trusted_keys",
    "verify_signature",
]

KEY_NAME = "audit-ed25519.pem"
_POSIX = os.name == "posix"
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


class SigningError(Exception):
    """The signing key or a trusted key cannot be used (one line naming the file and why)."""


def keys_dir() -> Path:
    """``<data dir>/keys``."""
    return data_dir() / "keys"


def key_path() -> Path:
    """``<data dir>/keys/audit-ed25519.pem``: this user's private key."""
    return keys_dir() / KEY_NAME


def trusted_dir() -> Path:
    """``<data dir>/keys/trusted``: ``.pub`` files of other people's public keys."""
    return keys_dir() / "trusted"


def _check(path: Path, st: os.stat_result, *, what: str, private: bool) -> None:
    """Refuse a link, another owner, and group/other access (all access for ``private``, write
    access otherwise). POSIX only: elsewhere the user's profile folder guards the files."""
    if stat.S_ISLNK(st.st_mode):
        raise SigningError(f"{path}: the {what} is a symbolic link; refused (remove the link and let sketchanim "
                           "create the key, or put the real file there)")
    if not _POSIX:
        return
    uid = os.geteuid()
    if st.st_uid != uid:
        raise SigningError(f"{path}: the {what} is owned by uid {st.st_uid}, not by this user (uid {uid}); refused")
    mask = 0o077 if private else 0o022
    if st.st_mode & mask:
        kind = "accessible" if private else "writable"
        raise SigningError(f"{path}: the {what} is {kind} by group or others (mode {stat.S_IMODE(st.st_mode):04o}); "
                           f"refused (chmod {'700' if stat.S_ISDIR(st.st_mode) else '600'} it if it is yours)")


def _check_folder(folder: Path, *, what: str, private: bool, create: bool) -> bool:
    """Check (creating it 0700 when ``create``) a key folder; False when it is absent."""
    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        if not create:
            return False
        try:
            folder.parent.mkdir(parents=True, exist_ok=True)
            os.mkdir(folder, 0o700)
        except FileExistsError:
            pass  # another process made it: checked below like any other
        except OSError as exc:
            raise SigningError(f"{folder}: cannot create the {what} ({exc.strerror or exc})") from None
        st = os.lstat(folder)
    except OSError as exc:
        raise SigningError(f"{folder}: cannot read the {what} ({exc.strerror or exc})") from None
    if not stat.S_ISDIR(st.st_mode) and not stat.S_ISLNK(st.st_mode):
        raise SigningError(f"{folder}: the {what} is not a folder; refused")
    _check(folder, st, what=what, private=private)
    return True


def _read_checked(path: Path, *, what: str, private: bool) -> bytes | None:
    """The bytes of a key file opened without following a link, after its checks; None when absent."""
    try:
        fd = os.open(path, os.O_RDONLY | _NOFOLLOW | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        return None
    except OSError as exc:
        if os.path.islink(path):
            _check(path, os.lstat(path), what=what, private=private)
        raise SigningError(f"{path}: cannot open the {what} ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise SigningError(f"{path}: the {what} is not a regular file; refused")
        _check(path, st, what=what, private=private)
        chunks = []
        while True:
            b = os.read(fd, 1 << 16)
            if not b:
                break
            chunks.append(b)
            if sum(map(len, chunks)) > 1 << 16:
                raise SigningError(f"{path}: the {what} is larger than 64 KiB; refused")
        return b"".join(chunks)
    finally:
        os.close(fd)


def _parse_private(path: Path, data: bytes) -> Ed25519PrivateKey:
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as exc:
        raise SigningError(f"{path}: not an unencrypted PEM private key ({exc})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise SigningError(f"{path}: the key is not an Ed25519 key ({type(key).__name__})")
    return key


def load_key() -> Ed25519PrivateKey | None:
    """This user's key, or None when none was made yet (nothing is created).

    Raises
    ------
    SigningError
        The key or its folder fails the checks of the module docstring, or does not parse.
    """
    folder = keys_dir()
    if not _check_folder(folder, what="key folder", private=True, create=False):
        return None
    path = key_path()
    data = _read_checked(path, what="private key file", private=True)
    return None if data is None else _parse_private(path, data)


def load_or_create_key() -> Ed25519PrivateKey:
    """This user's key, made on first use (see the module docstring for where and how).

    Raises
    ------
    SigningError
        The key or its folder fails the checks, or the key cannot be written.
    """
    key = load_key()
    if key is not None:
        return key
    folder = keys_dir()
    _check_folder(folder, what="key folder", private=True, create=True)
    path = key_path()
    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    tmp = folder / f".{KEY_NAME}.{os.getpid()}.{binascii.hexlify(os.urandom(6)).decode()}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o600)
    except OSError as exc:
        raise SigningError(f"{tmp}: cannot create the private key file ({exc.strerror or exc})") from None
    try:
        try:
            view = memoryview(pem)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            # link, not rename: a key another process made meanwhile is kept, and used
            os.link(tmp, path)
        except FileExistsError:
            pass
        except OSError:  # a file system without hard links
            if not os.path.lexists(path):
                os.replace(tmp, path)
    except OSError as exc:
        raise SigningError(f"{path}: cannot write the private key file ({exc.strerror or exc})") from None
    finally:
        try:
            os.unlink(tmp)
        except OSError:
            pass
    fsync_dir(folder)
    again = load_key()
    if again is None:  # pragma: no cover - removed between the write and the read
        raise SigningError(f"{path}: the private key file vanished after it was written")
    return again


def public_key_bytes(key) -> bytes:
    """The 32 raw bytes of the public key of ``key`` (a private or public Ed25519 key)."""
    pub = key.public_key() if isinstance(key, Ed25519PrivateKey) else key
    return pub.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def public_key_text(key) -> str:
    """Base64 of the raw public key of ``key`` (a key, or the 32 raw bytes): a ``.pub`` line."""
    raw = key if isinstance(key, (bytes, bytearray)) else public_key_bytes(key)
    return base64.b64encode(bytes(raw)).decode("ascii")


def fingerprint(public_bytes: bytes) -> str:
    """``"ed25519:"`` + the first 32 hex digits of sha256 of the 32 raw public-key bytes."""
    return "ed25519:" + hashlib.sha256(bytes(public_bytes)).hexdigest()[:32]


def key_fingerprint(*, create: bool = True) -> str | None:
    """The fingerprint of this user's key (made first when ``create``; None when there is none
    and ``create`` is False)."""
    key = load_or_create_key() if create else load_key()
    return None if key is None else fingerprint(public_key_bytes(key))


def sign(key: Ed25519PrivateKey, data: bytes) -> str:
    """Base64 of the Ed25519 signature (64 bytes) of ``data`` by ``key``."""
    return base64.b64encode(key.sign(bytes(data))).decode("ascii")


def verify_signature(public_bytes: bytes, data: bytes, sig) -> bool:
    """Whether ``sig`` (base64 text, or the 64 bytes) is a valid signature of ``data`` by the raw
    public key ``public_bytes``; False for malformed keys or signatures (of any type) too."""
    if isinstance(sig, str):
        try:
            raw_sig = base64.b64decode(sig, validate=True)
        except (binascii.Error, ValueError):
            return False
    elif isinstance(sig, (bytes, bytearray)):
        raw_sig = bytes(sig)
    else:  # a hostile entry's number or list: never bytes(n), which would allocate n bytes
        return False
    if not isinstance(public_bytes, (bytes, bytearray)) or len(raw_sig) != 64:
        return False
    try:
        pub = Ed25519PublicKey.from_public_bytes(bytes(public_bytes))
        pub.verify(raw_sig, bytes(data))
    except (InvalidSignature, ValueError, TypeError, binascii.Error):
        return False
    return True


def _parse_public(path: Path, data: bytes) -> bytes:
    text = data.decode("utf-8", "replace")
    if "-----BEGIN" in text:
        try:
            pub = serialization.load_pem_public_key(data)
        except (ValueError, TypeError) as exc:
            raise SigningError(f"{path}: not a PEM public key ({exc})") from None
        if not isinstance(pub, Ed25519PublicKey):
            raise SigningError(f"{path}: the public key is not an Ed25519 key ({type(pub).__name__})")
        return public_key_bytes(pub)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    if len(lines) != 1:
        raise SigningError(f"{path}: expected one line with the base64 of a 32-byte Ed25519 public key, "
                           f"found {len(lines)} lines")
    try:
        raw = base64.b64decode(lines[0], validate=True)
    except (binascii.Error, ValueError):
        raise SigningError(f"{path}: the line is not base64 (expected the base64 of a 32-byte Ed25519 public "
                           "key)") from None
    if len(raw) != 32:
        raise SigningError(f"{path}: the key is {len(raw)} bytes, an Ed25519 public key is 32")
    return raw


def trusted_keys(*, own: bool = True) -> dict[str, bytes]:
    """The public keys whose signatures verify: this user's own (when ``own`` and it exists;
    none is created) and every ``<data dir>/keys/trusted/*.pub``.

    Returns
    -------
    dict
        fingerprint -> 32 raw public-key bytes.

    Raises
    ------
    SigningError
        A key file or folder fails its checks or does not parse (one line naming it).
    """
    out: dict[str, bytes] = {}
    if own:
        key = load_key()
        if key is not None:
            raw = public_key_bytes(key)
            out[fingerprint(raw)] = raw
    folder = trusted_dir()
    if not _check_folder(keys_dir(), what="key folder", private=True, create=False):
        return out
    if not _check_folder(folder, what="trusted keys folder", private=False, create=False):
        return out
    for p in sorted(folder.glob("*.pub")):
        data = _read_checked(p, what="trusted public key file", private=False)
        if data is None:
            continue
        raw = _parse_public(p, data)
        out[fingerprint(raw)] = raw
    return out
