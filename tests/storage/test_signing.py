"""The user's Ed25519 audit key: made on first use with owner-only permissions, refused when a
link, another user's, or open to group / others; trusted public keys in raw base64 or PEM."""

from __future__ import annotations

import base64
import os
import stat

import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from sketchanim.storage import signing
from sketchanim.storage.audit import AuditError, AuditLog, audit_path, verify
from sketchanim.storage.signing import SigningError

posix_only = pytest.mark.skipif(os.name != "posix", reason="POSIX permissions and owners")


@pytest.fixture(autouse=True)
def data_dir(tmp_path, monkeypatch):
    d = tmp_path / "data"
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(d))
    return d


def _mode(p) -> int:
    return stat.S_IMODE(os.lstat(p).st_mode)


@posix_only
def test_key_is_made_on_first_use_owner_only(data_dir):
    assert signing.load_key() is None and signing.key_fingerprint(create=False) is None
    assert not (data_dir / "keys").exists()  # asking does not create
    key = signing.load_or_create_key()
    path = data_dir / "keys" / "audit-ed25519.pem"
    assert signing.key_path() == path and path.is_file()
    assert _mode(data_dir / "keys") == 0o700 and _mode(path) == 0o600
    assert os.stat(path).st_uid == os.geteuid()
    assert path.read_bytes().startswith(b"-----BEGIN PRIVATE KEY-----")
    assert [p.name for p in (data_dir / "keys").iterdir()] == ["audit-ed25519.pem"]  # no temporary left
    # the same key on every later use
    again = signing.load_or_create_key()
    assert signing.public_key_bytes(again) == signing.public_key_bytes(key)
    fp = signing.key_fingerprint()
    import hashlib

    assert fp == "ed25519:" + hashlib.sha256(signing.public_key_bytes(key)).hexdigest()[:32]
    assert len(fp) == len("ed25519:") + 32


def test_sign_and_verify_signature():
    key = signing.load_or_create_key()
    pub = signing.public_key_bytes(key)
    sig = signing.sign(key, b"entry bytes")
    assert len(base64.b64decode(sig)) == 64
    assert signing.verify_signature(pub, b"entry bytes", sig)
    assert not signing.verify_signature(pub, b"entry bytez", sig)
    other = signing.public_key_bytes(Ed25519PrivateKey.generate())
    assert not signing.verify_signature(other, b"entry bytes", sig)
    assert not signing.verify_signature(pub, b"entry bytes", "not base64!")
    assert not signing.verify_signature(b"short", b"entry bytes", sig)


@posix_only
def test_group_writable_key_folder_is_refused(data_dir):
    signing.load_or_create_key()
    os.chmod(data_dir / "keys", 0o770)
    with pytest.raises(SigningError) as err:
        signing.load_or_create_key()
    msg = str(err.value)
    assert str(data_dir / "keys") in msg and "group or others" in msg and "0770" in msg and "\n" not in msg
    # opening a log, or appending to one, then fails with one line naming the log and the key
    # folder; nothing is written
    p = audit_path(data_dir.parent / "case.sketchanim")
    with pytest.raises(AuditError, match="the trusted keys cannot be used") as err:
        AuditLog.open(p)
    assert str(data_dir / "keys") in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(AuditError, match=str(data_dir / "keys")):
        AuditLog.open(p, strict=False).append("export", {})
    v = verify(p)
    assert v.status == "failed" and "group or others" in v.problems[0]
    assert not p.exists()


@posix_only
def test_key_file_readable_by_others_is_refused(data_dir):
    signing.load_or_create_key()
    os.chmod(signing.key_path(), 0o644)
    with pytest.raises(SigningError, match=r"accessible by group or others \(mode 0644\)"):
        signing.load_or_create_key()


@posix_only
def test_key_file_owned_by_someone_else_is_refused(data_dir):
    if os.geteuid() != 0:
        pytest.skip("giving a file to another user needs root")
    signing.load_or_create_key()
    os.chown(signing.key_path(), 12345, -1)
    with pytest.raises(SigningError, match="owned by uid 12345, not by this user"):
        signing.load_or_create_key()
    # and the folder
    os.chown(signing.key_path(), os.geteuid(), -1)
    os.chown(data_dir / "keys", 12345, -1)
    with pytest.raises(SigningError, match="key folder is owned by uid 12345"):
        signing.load_or_create_key()


@posix_only
def test_planted_links_are_refused(data_dir, tmp_path):
    # the attacker's own key, linked where the user's key goes
    planted = tmp_path / "planted.pem"
    planted.write_bytes(Ed25519PrivateKey.generate().private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
    os.chmod(planted, 0o600)
    (data_dir / "keys").mkdir(parents=True, mode=0o700)
    os.symlink(planted, signing.key_path())
    with pytest.raises(SigningError, match="private key file is a symbolic link"):
        signing.load_or_create_key()
    os.unlink(signing.key_path())
    os.rmdir(data_dir / "keys")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(mode=0o700)
    os.symlink(elsewhere, data_dir / "keys")
    with pytest.raises(SigningError, match="key folder is a symbolic link"):
        signing.load_or_create_key()
    assert list(elsewhere.iterdir()) == []


def test_trusted_keys_raw_base64_and_pem(data_dir):
    own = signing.load_or_create_key()
    a, b = Ed25519PrivateKey.generate(), Ed25519PrivateKey.generate()
    trusted = signing.trusted_dir()
    trusted.mkdir(mode=0o700)
    (trusted / "alice.pub").write_text("# Alice, lab 2\n" + signing.public_key_text(a) + "\n")
    (trusted / "bob.pub").write_bytes(b.public_key().public_bytes(serialization.Encoding.PEM,
                                                                  serialization.PublicFormat.SubjectPublicKeyInfo))
    (trusted / "notes.txt").write_text("ignored: not .pub")
    keys = signing.trusted_keys()
    fps = {signing.fingerprint(signing.public_key_bytes(k)) for k in (own, a, b)}
    assert set(keys) == fps
    assert set(signing.trusted_keys(own=False)) == fps - {signing.key_fingerprint()}
    # a malformed file is one line naming it
    (trusted / "bad.pub").write_text("c2hvcnQ=\n")
    with pytest.raises(SigningError, match=r"bad\.pub: the key is 5 bytes, an Ed25519 public key is 32"):
        signing.trusted_keys()
    (trusted / "bad.pub").write_text("two\nlines\n")
    with pytest.raises(SigningError, match=r"bad\.pub: expected one line"):
        signing.trusted_keys()


@posix_only
def test_group_writable_trusted_folder_is_refused_and_fails_verification(data_dir, tmp_path):
    log = AuditLog.open(audit_path(tmp_path / "case.sketchanim"))
    log.append("export", {})
    signing.trusted_dir().mkdir(mode=0o700)
    os.chmod(signing.trusted_dir(), 0o777)
    with pytest.raises(SigningError, match="trusted keys folder is writable by group or others"):
        signing.trusted_keys()
    v = verify(log.path)
    assert v.status == "failed" and not v.ok
    assert any("trusted keys folder is writable by group or others" in p for p in v.problems)
