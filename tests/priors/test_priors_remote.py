"""A registry that is a URL, against real servers on 127.0.0.1 started here: moto's S3 server (ThreadedMotoServer)
for s3://, Python's http.server serving a `priors mirror` folder for the read-only https:// (here http://) mirror.
Publish, two concurrent publishers, pull, tamper, offline from the cache."""
from __future__ import annotations

import functools
import http.server
import logging
import multiprocessing as mp
import threading
import uuid
from dataclasses import replace

import pytest

# no importorskip: the dev extra installs s3fs and moto[server], and a missing one must fail CI, not skip
import moto.server as moto_server

import priors
from core.identity import sha256_file
from priors.artifact import write_artifact
from priors.errors import ArtifactIntegrityError, PublishConflictError, RegistryUnreachableError
from priors.registry import Registry
from priors.remote import RemoteRegistry, mirror, open_registry


@pytest.fixture
def s3(monkeypatch, tmp_path):
    """A fresh moto S3 server and bucket; the endpoint and credentials come from the environment, as they would
    for a user (never from our files). Yields (url, boto3 client, server)."""
    import boto3

    logging.getLogger("werkzeug").setLevel(logging.ERROR)
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    for var in ("AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_ENDPOINT_URL", "AWS_CONFIG_FILE",
                "AWS_SHARED_CREDENTIALS_FILE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "testing")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "testing")
    monkeypatch.setenv("AWS_DEFAULT_REGION", "us-east-1")
    monkeypatch.setenv("AWS_ENDPOINT_URL_S3", f"http://{host}:{port}")
    monkeypatch.setenv("SPORTSCAP_CACHE", str(tmp_path / "cache"))
    client = boto3.client("s3")
    bucket = f"lab-{uuid.uuid4().hex[:12]}"  # moto keeps its buckets per process, not per server
    client.create_bucket(Bucket=bucket)
    client.bucket = bucket
    stopped = []
    yield f"s3://{bucket}/priors", client, lambda: stopped.append(server.stop())
    if not stopped:
        server.stop()


@pytest.fixture
def art_files(built, tmp_path):
    """diving@1.0.0 twice (other content), diving@1.1.0."""
    out = {}
    for key, version, notes in (("a", "1.0.0", ""), ("b", "1.0.0", "another build"), ("c", "1.1.0", "")):
        p = tmp_path / f"{key}.h5"
        write_artifact(replace(built.artifact, version=version, notes=notes), p)
        out[key] = p
    return out


def _keys(client) -> list[str]:
    return sorted(o["Key"] for o in client.list_objects_v2(Bucket=client.bucket).get("Contents", []))


def test_publish_to_s3_keeps_the_local_rules(s3, art_files):
    url, client, _ = s3
    reg = open_registry(url)
    assert isinstance(reg, RemoteRegistry) and not reg.read_only
    first = reg.publish(art_files["a"])
    assert first.status == "published" and first.path == f"{url}/diving/diving@1.0.0.h5"
    assert first.record.sha256 == sha256_file(art_files["a"])
    assert reg.publish(art_files["a"]).status == "unchanged"
    with pytest.raises(PublishConflictError, match="already published with other content"):
        reg.publish(art_files["b"])
    reg.publish(art_files["c"])
    assert reg.resolve("diving@latest").version == "1.1.0"
    reg.deprecate("diving@1.1.0", "bad labels")
    assert reg.resolve("diving@latest").version == "1.0.0"
    assert reg.resolve("diving@1.1.0").deprecated == "bad labels"
    # nothing deleted: both versions, both records, the deprecation note
    assert _keys(client) == ["priors/diving/diving@1.0.0.h5", "priors/diving/diving@1.0.0.json",
                             "priors/diving/diving@1.1.0.deprecated.json", "priors/diving/diving@1.1.0.h5",
                             "priors/diving/diving@1.1.0.json"]
    body = client.get_object(Bucket=client.bucket, Key="priors/diving/diving@1.0.0.h5")["Body"].read()
    assert body == art_files["a"].read_bytes()  # the conflicting publish changed nothing


def _publish(args):
    url, path = args
    try:
        return open_registry(url).publish(path).status
    except PublishConflictError:
        return "conflict"


def test_two_concurrent_s3_publishers_have_exactly_one_winner(s3, built, tmp_path):
    url, client, _ = s3
    paths = []
    for i in range(4):
        p = tmp_path / f"c{i}.h5"
        write_artifact(replace(built.artifact, notes=f"build {i}"), p)
        paths.append(p)
    with mp.get_context("spawn").Pool(4) as pool:  # the environment (endpoint, keys) goes with them
        statuses = pool.map(_publish, [(url, p) for p in paths])
    assert sorted(statuses) == ["conflict"] * 3 + ["published"]
    winner = paths[statuses.index("published")]
    rec = open_registry(url).resolve("diving@1.0.0")
    assert rec.sha256 == sha256_file(winner)
    assert priors.load("diving@1.0.0", registry=url).digest == rec.content_digest


def test_pull_and_load_verify_and_cache(s3, art_files, tmp_path):
    url, client, _ = s3
    pub = open_registry(url).publish(art_files["a"])
    out = open_registry(url).pull("diving@latest", tmp_path / "pulled")
    assert out.name == "diving@1.0.0.h5" and sha256_file(out) == pub.record.sha256
    space = priors.load("diving@1.0.0", registry=url)
    assert space.digest == pub.record.content_digest
    blob = tmp_path / "cache" / "priors" / "artifacts" / (pub.record.content_digest.removeprefix("sha256:") + ".h5")
    assert blob.is_file() and sha256_file(blob) == pub.record.sha256  # keyed by content digest


def test_a_tampered_remote_artifact_is_refused(s3, art_files, tmp_path, capsys):
    import cli

    url, client, _ = s3
    open_registry(url).publish(art_files["a"])
    key = "priors/diving/diving@1.0.0.h5"
    client.put_object(Bucket=client.bucket, Key=key, Body=art_files["b"].read_bytes())  # someone overwrites the object
    with pytest.raises(ArtifactIntegrityError, match="do not match the published sha256"):
        priors.load("diving@1.0.0", registry=url)
    code = cli.main(["priors", "pull", "diving@1.0.0", "--to", str(tmp_path / "p"), "--registry", url])
    err = capsys.readouterr().err
    assert code == 1 and "refused" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "p").exists() and not list((tmp_path / "cache" / "priors" / "artifacts").glob("*.h5"))
    # the record rewritten to match the new bytes: the content digest still gives it away
    import json

    rec = json.loads(client.get_object(Bucket=client.bucket, Key="priors/diving/diving@1.0.0.json")["Body"].read())
    rec["sha256"] = sha256_file(art_files["b"])
    client.put_object(Bucket=client.bucket, Key="priors/diving/diving@1.0.0.json", Body=json.dumps(rec).encode())
    with pytest.raises(ArtifactIntegrityError, match="the record says"):
        priors.load("diving@1.0.0", registry=url)


def test_a_record_changed_after_caching_is_refused(s3, art_files):
    import json

    url, client, _ = s3
    open_registry(url).publish(art_files["a"])
    priors.load("diving@1.0.0", registry=url)
    rec = json.loads(client.get_object(Bucket=client.bucket, Key="priors/diving/diving@1.0.0.json")["Body"].read())
    rec["sha256"] = "0" * 64
    client.put_object(Bucket=client.bucket, Key="priors/diving/diving@1.0.0.json", Body=json.dumps(rec).encode())
    with pytest.raises(ArtifactIntegrityError, match="changed since this machine cached it"):
        priors.load("diving@1.0.0", registry=url)


def test_offline_from_the_cache(s3, art_files, caplog, monkeypatch):
    url, client, stop = s3
    reg = open_registry(url)
    reg.publish(art_files["a"])
    reg.publish(art_files["c"])
    want = priors.load("diving@latest", registry=url).digest  # 1.1.0, now cached
    priors.load("diving@1.0.0", registry=url)
    stop()
    monkeypatch.setenv("AWS_MAX_ATTEMPTS", "1")  # a refused connection is not worth retrying here
    with caplog.at_level(logging.WARNING, logger="priors.remote"):
        space = priors.load("diving@latest", registry=url)
    assert space.version == "1.1.0" and space.digest == want
    assert any("resolved from the local cache" in r.getMessage() for r in caplog.records), caplog.text
    assert priors.load("diving@1.0.0", registry=url).version == "1.0.0"
    with pytest.raises(RegistryUnreachableError, match="has not cached diving@2.0.0"):
        priors.load("diving@2.0.0", registry=url)
    with pytest.raises(RegistryUnreachableError):
        reg.publish(art_files["b"])


@pytest.fixture
def serve():
    """serve(folder) -> http://127.0.0.1:PORT of a stdlib http.server over `folder` (stopped afterwards)."""
    servers = []

    def start(folder):
        handler = functools.partial(_QuietHandler, directory=str(folder))
        srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        servers.append(srv)
        return f"http://127.0.0.1:{srv.server_address[1]}"

    yield start
    for srv in servers:
        srv.shutdown()
        srv.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # keep the test output readable
        pass


def test_mirror_served_over_http(s3, art_files, tmp_path, serve, capsys, monkeypatch):
    import cli

    url, client, _ = s3
    reg = open_registry(url)
    reg.publish(art_files["a"])
    reg.publish(art_files["c"])
    reg.deprecate("diving@1.1.0", "bad labels")
    site = tmp_path / "site"
    assert cli.main(["priors", "mirror", "--to", str(site), "--registry", url, "--json"]) == 0
    assert '"records": 2' in capsys.readouterr().out
    assert Registry(site).resolve("diving@latest").version == "1.0.0"  # also a registry folder as it is
    base = serve(site) + "/"
    monkeypatch.setenv("SPORTSCAP_CACHE", str(tmp_path / "cache2"))  # another machine
    mirror_reg = open_registry(base)
    assert mirror_reg.read_only
    assert [r.spec for r in mirror_reg.records()] == ["diving@1.0.0", "diving@1.1.0"]
    assert mirror_reg.resolve("diving@1.1.0").deprecated == "bad labels"
    assert priors.load("diving@latest", registry=base).version == "1.0.0"
    assert cli.main(["priors", "list", "--registry", base]) == 0
    assert "DEPRECATED: bad labels" in capsys.readouterr().out
    code = cli.main(["priors", "deprecate", "diving@1.0.0", "--reason", "x", "--registry", base])
    err = capsys.readouterr().err
    assert code == 2 and "read-only mirror" in err and len(err.strip().splitlines()) == 1
    # a tampered mirror file is refused (fresh cache: nothing pulled yet of 1.1.0)
    target = site / "diving" / "diving@1.1.0.h5"
    target.chmod(0o644)
    target.write_bytes(art_files["a"].read_bytes())
    with pytest.raises(ArtifactIntegrityError, match="refused"):
        priors.load("diving@1.1.0", registry=base)
    # re-mirroring is a no-op for what is there, and refuses a changed published file
    with pytest.raises(PublishConflictError):
        mirror(open_registry(url), site)


def test_registry_urls_that_cannot_work_are_one_line(capsys, tmp_path, monkeypatch):
    import cli

    monkeypatch.setenv("SPORTSCAP_CACHE", str(tmp_path / "cache"))
    for reg, needle in (("ftp://host/x", "not supported"), ("file://relative/x", "absolute path"),
                        ("http://127.0.0.1:9/", "cannot be reached")):
        code = cli.main(["priors", "show", "diving@1.0.0", "--registry", reg])
        err = capsys.readouterr().err
        assert code != 0 and needle in err and len(err.strip().splitlines()) == 1, (reg, err)


def test_file_url_is_the_local_folder(art_files, tmp_path):
    reg = open_registry(f"file://{tmp_path / 'reg'}")
    assert type(reg) is Registry and reg.root == tmp_path / "reg"
    reg.publish(art_files["a"])
    assert priors.load("diving@1.0.0", registry=f"file://{tmp_path / 'reg'}").version == "1.0.0"


def test_the_trainer_takes_the_same_urls(s3, art_files, tmp_path, capsys):
    """`sportscap train-synth --prior diving@1.0.0 --registry s3://...`: the trainer pulls through the cache."""
    import cli
    from body.testing import make_toy_smpl_arrays, write_smplx_npz

    url, client, _ = s3
    open_registry(url).publish(art_files["a"])
    model = write_smplx_npz(make_toy_smpl_arrays(), tmp_path / "toy.npz")
    out = tmp_path / "synth"
    assert cli.main(["train-synth", "--prior", "diving@1.0.0", "--registry", url, "--body-model", str(model),
                     "--out", str(out), "--n", "4", "--size", "16"]) == 0, capsys.readouterr().err
    assert (out / "pairs.h5").is_file()


def test_list_of_a_registry_that_does_not_answer_says_so(tmp_path, monkeypatch, capsys):
    # a mistyped or down URL must not read as "no priors published": a warning names it, the cache is listed
    import socket

    import cli

    monkeypatch.setenv("SPORTSCAP_CACHE", str(tmp_path / "cache"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]   # closed again: nothing listens there
    url = f"http://127.0.0.1:{port}/registry"
    assert cli.main(["priors", "list", "--registry", url]) == 0
    out, err = capsys.readouterr()
    assert f"registry {url} cannot be reached" in err
    assert out.strip() == "nothing cached from this registry"
