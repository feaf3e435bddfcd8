"""Damaged Betaflight blackbox files (`quadmodel.identification.blackbox`): a bad header, lost
frames, several sessions, files that are no blackbox log; each one gives one specific
`LogError`, or a warning below `MAX_LOST_FRACTION`. The variants are edited copies of the
real flight in ``data/betaflight``, cut short where the point allows (decoding runs at
about 1 s per MB)."""

import hashlib
import json
import re
import signal

import numpy as np
import pytest

from quadmodel.__main__ import main
from quadmodel.identification import blackbox
from quadmodel.identification.logs import LogError

LOG = blackbox.EXAMPLE_LOG


@pytest.fixture(scope="session")
def raw():
    return LOG.read_bytes()


@pytest.fixture(scope="session")
def header_end(raw):
    """The byte after the real log's last header line."""
    return raw.index(b"\nE", raw.index(b"H features:")) + 1


@pytest.fixture(scope="session")
def short(raw):
    """The header and the first frames, 200 kB in all (3.65 s of flight)."""
    return raw[:200_000]


@pytest.fixture
def no_hang():
    """Fail instead of hanging: the decoder loops forever on some headers."""
    def expire(*_):
        raise TimeoutError("the blackbox reader did not return within 20 s")
    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def write(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    return path


# --- 1. the header is checked before the frames ----------------------------------------

HEADERS = [  # (line of the real log, its damaged copy, expected message)
    (b"H P interval:1/4", b"H P interval:0/1",      # the decoder loops forever
     r"'H P interval:0/1' is not valid; expected NUM/DENOM with 1 <= NUM <= DENOM <= 256"),
    (b"H P interval:1/4", b"H P interval:1/0", r"'H P interval:1/0' is not valid"),  # 1/0
    (b"H P interval:1/4", b"H P interval:-1/4", r"'H P interval:-1/4' is not valid"),
    (b"H P interval:1/4", b"H P interval:1/100000", r"'H P interval:1/100000' is not valid"),
    (b"H P interval:1/4", b"H P interval:a/b", r"'H P interval:a/b' is not valid"),
    (b"H I interval:32", b"H I interval:0", r"'H I interval:0' is not valid; expected a "
                                            r"whole number 1..65535"),
    (b"H Data version:2", b"H Data version:x", r"'H Data version:x' is not valid; expected "
                                               r"1 or 2"),
    (b"H minthrottle:1070", b"H minthrottle:1.5e3", r"'H minthrottle:1.5e3' is not valid"),
    (b"H motorOutput:138,2047", b"H motorOutput:138", r"'H motorOutput:138' is not valid; "
                                                      r"expected two whole numbers"),
    (b"H gyro_scale:0x3f800000", b"H gyro_scale:zz", r"'H gyro_scale:zz' is not valid; "
                                                     r"expected a positive float"),
    (b"H gyro_scale:0x3f800000", b"H gyro_scale:0x7f800000", r"gyro_scale:0x7f800000"),  # inf
    (b"H gyro_scale:0x3f800000", b"H gyro_scale:0x00000000", r"gyro_scale:0x00000000"),
    (b"H gyro_scale:0x3f800000\n", b"", r"the header lacks 'H gyro_scale:'"),
    (b"H P interval:1/4\n", b"", r"the header lacks 'H P interval:'"),
    (b"H rcRate:140", b"H rcRate:abc", r"header field 'rcRate' \(rc_rates\) is 'abc'; "
                                       r"expected numbers 0..255"),
    (b"H rcExpo:10", b"H rcExpo:150", r"'rcExpo' \(rc_expo\) is 150; expected numbers 0..100"),
    (b"H rates:70,70,70", b"H rates:70,70,170", r"'rates' is \[70, 70, 170\]"),
]


@pytest.mark.parametrize("line, damaged, message", HEADERS,
                         ids=[d.decode() or f"no {l.decode().split(':')[0][2:]}"
                              for l, d, _ in HEADERS])
def test_a_damaged_header_is_refused_before_decoding(short, tmp_path, no_hang, line, damaged,
                                                     message):
    assert short.count(line) == 1
    path = write(tmp_path, "damaged.BBL", short.replace(line, damaged))
    with pytest.raises(LogError, match=message) as info:
        blackbox.read_blackbox(path)
    assert str(info.value).startswith("damaged.BBL: ")
    assert "\n" not in str(info.value)


def test_check_header_reads_the_raw_text():
    good = {"Data version": "2", "P interval": "1/4", "gyro_scale": "0x3f800000",
            "I interval": "32"}
    blackbox.check_header(good)
    blackbox.check_header({**good, "P interval": "4"})            # Betaflight 4: "P interval:N"
    with pytest.raises(LogError, match=r"my.bbl: header field 'H P interval:0' is not valid"):
        blackbox.check_header({**good, "P interval": "0"}, "my.bbl")
    with pytest.raises(LogError, match=r"'H I interval:x'"):
        blackbox.check_header({**good, "I interval": "x"})


def test_a_damaged_field_definition_names_the_decoders_complaint(short, tmp_path):
    pred = re.search(rb"H Field P predictor:[^\n]*", short).group(0)
    path = write(tmp_path, "pred.BBL", short.replace(pred, pred.replace(b"6,2,", b"6,77,")))
    with pytest.raises(LogError, match=r"pred.BBL: cannot decode the frames \(Unsupported "
                                       r"field predictor 77\); the file is damaged"):
        blackbox.read_blackbox(path)


# --- 2. lost frames: counted, located, refused above MAX_LOST_FRACTION -------------------

@pytest.fixture(scope="session")
def full(raw):
    return blackbox.decode_session(LOG)


def test_the_real_log_loses_nothing(full):
    assert full.lost_frames == 0 and full.warnings == () and len(full.frames) == 76_337
    assert full.session == full.sessions == 1
    assert all(full.stats["frame"][m]["corrupt"] == full.stats["frame"][m]["desync"] == 0
               for m in "IP")


@pytest.mark.slow
def test_a_missing_400_kb_chunk_is_refused(raw, tmp_path):
    """The issue's case: without the check, 29,031 frames (14.7 s) of the 31 s that remain
    were fitted without a word; the decoder rejects every frame after the cut (the loop
    iteration jumps by more than it accepts)."""
    path = write(tmp_path, "cut.BBL", raw[:800_000] + raw[1_200_000:])
    with pytest.raises(LogError) as info:
        blackbox.read_blackbox(path)
    message = str(info.value)
    lost, total, percent = re.search(r"([\d,]+) of ([\d,]+) frames \((\d+) %\) lost",
                                     message).groups()
    lost, total = int(lost.replace(",", "")), int(total.replace(",", ""))
    assert 30_000 < lost < total < 76_337 and int(percent) == round(100 * lost / total)
    span = float(re.search(r"after t = ([\d.]+) s", message).group(1))
    assert 14 < span < 15.5                         # 800 kB of the 2.1-MB, 38.8-s log
    assert "out of sync" in message and "More than 5% of the flight is lost" in message
    assert "save the log from the flight controller again" in message


def test_a_small_gap_is_a_warning_that_says_where(raw, tmp_path):
    # 10 kB cut at 300 kB (5.5 s): the decoder accepts the frames after it.
    path = write(tmp_path, "gap.BBL", raw[:300_000] + raw[310_000:400_000])
    log = blackbox.read_blackbox(path)
    assert 300 < log.lost_frames < 450             # ~27 bytes per frame
    lost, start, stop = re.search(r"([\d,]+) of [\d,]+ frames \([\d.]+ %\) lost, "
                                  r"t = ([\d.]+)-([\d.]+) s", log.warnings[0]).groups()
    assert int(lost.replace(",", "")) == log.lost_frames
    assert 5.3 < float(start) < 5.7 and 0.1 < float(stop) - float(start) < 0.3
    assert "interpolates across them" in log.warnings[0]
    # The threshold is the module constant.
    assert log.lost_frames < blackbox.MAX_LOST_FRACTION * (log.raw_frames + log.lost_frames)


def test_the_threshold_is_max_lost_fraction(raw, tmp_path, monkeypatch):
    path = write(tmp_path, "gap.BBL", raw[:300_000] + raw[310_000:400_000])
    monkeypatch.setattr(blackbox, "MAX_LOST_FRACTION", 0.01)
    with pytest.raises(LogError, match=r"More than 1% of the flight is lost"):
        blackbox.read_blackbox(path)


def test_overwritten_bytes_are_counted_as_corrupt(raw, tmp_path):
    damaged = bytearray(raw[:400_000])
    damaged[300_000:305_000] = np.random.default_rng(1).integers(0, 256, 5_000,
                                                                 dtype=np.uint8).tobytes()
    log = blackbox.read_blackbox(write(tmp_path, "noise.BBL", bytes(damaged)))
    assert log.lost_frames > 100
    corrupt = int(re.search(r"\(([\d,]+) corrupt", log.warnings[0]).group(1).replace(",", ""))
    assert corrupt > 0


# --- 3. sessions ------------------------------------------------------------------------

@pytest.mark.slow
def test_several_sessions_are_listed_and_refused(short, raw, tmp_path):
    path = write(tmp_path, "two.BBL", short + raw[:100_000])
    with pytest.raises(LogError) as info:
        blackbox.read_blackbox(path)
    message = str(info.value)
    assert message.startswith("two.BBL holds 2 sessions (flights): 1: 3.7 s, 7,200 frames; "
                              "2: 1.")
    assert message.endswith("pick one with --session N (numbered from 1)")
    one, two = (blackbox.read_blackbox(path, session=k) for k in (1, 2))
    assert (one.session, two.session) == (1, 2) and two.raw_duration < one.raw_duration
    alone = blackbox.decode(write(tmp_path, "one.BBL", short))
    np.testing.assert_array_equal(blackbox.decode(path, session=1)[0], alone[0])
    assert [(s.index, s.frames, s.problem) for s in blackbox.list_sessions(path)][0] == \
        (1, 7_200, None)
    for bad in (0, 3, True, 1.5):
        with pytest.raises(LogError, match=r"holds 2 session\(s\); session .* does not exist "
                                           r"\(sessions are numbered 1..2\)"):
            blackbox.read_blackbox(path, session=bad)


def test_an_empty_first_session_is_skipped_and_said(short, raw, header_end, tmp_path):
    path = write(tmp_path, "empty-first.BBL", raw[:header_end] + short)
    log = blackbox.read_blackbox(path)
    assert log.session == 2 and log.raw_frames == 7_200
    assert log.warnings[0] == "empty-first.BBL holds 2 sessions; empty, skipped: 1; using " \
                              "session 2"
    with pytest.raises(LogError, match=r"session 1 of 2: 0 frames decoded; the log holds no "
                                       r"flight data \(a header without frames"):
        blackbox.read_blackbox(path, session=1)
    assert blackbox.list_sessions(path)[0].problem == "empty"
    with pytest.raises(LogError, match="holds 2 sessions, all empty"):
        blackbox.read_blackbox(write(tmp_path, "empty.BBL", raw[:header_end] * 2))


def test_a_damaged_session_is_listed_with_its_problem(short, tmp_path):
    bad = short.replace(b"H P interval:1/4", b"H P interval:0/1")
    path = write(tmp_path, "mixed.BBL", bad + short)
    with pytest.raises(LogError, match=r"mixed.BBL holds 2 sessions \(flights\): 2: 3.7 s, "
                                       r"7,200 frames; damaged: 1 \(.*'H P interval:0/1'"):
        blackbox.read_blackbox(path)
    assert blackbox.read_blackbox(path, session=2).raw_frames == 7_200


# --- 4. files that are no (whole) blackbox log -------------------------------------------

def test_files_that_are_not_blackbox_logs_say_what_they_are(tmp_path, raw, header_end):
    cases = {
        "random.BBL": (np.random.default_rng(0).integers(0, 256, 50_000, dtype=np.uint8)
                       .tobytes(), "is binary data without the blackbox header"),
        "table.BBL": (b"t,phi,theta\n0,0.1,0.2\n", "is a text file (first line 't,phi,theta')"),
        "empty.BBL": (b"", "is empty (0 bytes)"),
        "packed.BBL": (b"\x1f\x8b\x08\x00" + bytes(40), "is gzip-compressed data"),
        "table2.BBL": (b"PAR1" + bytes(40), "is a Parquet file"),
        "front.BBL": (raw[70:50_000], "has blackbox header lines but no 'H Product:Blackbox"),
    }
    for name, (data, what) in cases.items():
        with pytest.raises(LogError) as info:
            blackbox.read_blackbox(write(tmp_path, name, data))
        assert str(info.value).startswith(f"{name} {what}"), name
        assert "not a Betaflight blackbox log" in str(info.value)


def test_truncated_files(raw, header_end, tmp_path):
    # Cut inside a header line, and right after the header: refused.
    with pytest.raises(LogError, match=r"cut.BBL ends inside its header, at byte 2,000: the "
                                       r"file is truncated"):
        blackbox.read_blackbox(write(tmp_path, "cut.BBL", raw[:2_000]))
    with pytest.raises(LogError, match=r"0 frames decoded; the log holds no flight data \(the "
                                       r"file ends after its header"):
        blackbox.read_blackbox(write(tmp_path, "bare.BBL", raw[:header_end]))
    # Cut inside the frames: the frames before the cut are a shorter flight, said so.
    log = blackbox.read_blackbox(write(tmp_path, "half.BBL", raw[:100_001]))
    assert log.lost_frames == 0 and len(log.warnings) == 1
    assert re.fullmatch(r"half.BBL ends at t = 1\.\d\d s without Betaflight's end-of-log "
                        r"marker: .*", log.warnings[0])


# --- the command line ---------------------------------------------------------------------

def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_cli_session_and_warnings(short, raw, header_end, tmp_path, capsys):
    two = write(tmp_path, "two.BBL", short + short)
    before = digest(two)
    assert main(["identify", str(two), "--axis", "roll"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: two.BBL holds 2 sessions")
    assert "--session N" in err
    code = main(["identify", str(two), "--session", "2", "--axis", "roll", "--start", "0.5",
                 "--stop", "3.5", "--json"])
    captured = capsys.readouterr()
    assert code == 0
    (out,) = json.loads(captured.out)
    assert out["axis"] == "roll" and len(out["warnings"]) == 1
    assert "session 2 of 2 ends at t = 3.65 s without Betaflight's end-of-log" in \
        out["warnings"][0]
    assert f"warning: {out['warnings'][0]}\n" in captured.err
    assert digest(two) == before                   # the input is read, never written
    with pytest.raises(SystemExit) as exit_:
        main(["identify", str(two), "--session", "0"])
    assert exit_.value.code == 2 and "--session takes a session number" in \
        capsys.readouterr().err
    csv = tmp_path / "flight.csv"
    csv.write_text("t,x\n0,1\n")
    assert main(["identify", str(csv), "--session", "1"]) == 2
    assert "--session applies to Betaflight .bbl/.bfl files only" in capsys.readouterr().err


def test_cli_says_which_session_it_fits_when_the_first_is_empty(short, raw, header_end,
                                                                 tmp_path, capsys):
    """An arm of no duration before the flight: one warning line, on stderr and in the JSON
    entry of every axis, naming the empty session and the one fitted."""
    path = write(tmp_path, "empty-first.BBL", raw[:header_end] + short)
    code = main(["identify", str(path), "--axis", "all", "--start", "0.5", "--stop", "3.5",
                 "--json"])
    captured = capsys.readouterr()
    assert code == 0
    said = "empty-first.BBL holds 2 sessions; empty, skipped: 1; using session 2"
    assert captured.err.count(said) == 1 and f"warning: {said}\n" in captured.err
    fits = json.loads(captured.out)
    assert [f["axis"] for f in fits] == ["roll", "pitch", "yaw"]
    assert all(f["warnings"][0] == said for f in fits)


def test_cli_refuses_a_damaged_file_in_one_line(raw, tmp_path, capsys, no_hang):
    cut = write(tmp_path, "cut.BBL", raw[:300_000] + raw[700_000:1_000_000])
    assert main(["identify", str(cut)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.match(r"error: cut.BBL: [\d,]+ of [\d,]+ frames "
                                             r"\(\d+ %\) lost, after t = 5.\d\d s", err)
    loop = write(tmp_path, "loop.BBL", raw[:100_000].replace(b"H P interval:1/4",
                                                             b"H P interval:0/1"))
    assert main(["identify", str(loop)]) == 2
    assert "'H P interval:0/1' is not valid" in capsys.readouterr().err
