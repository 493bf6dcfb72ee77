"""The experimenter runs a study end to end in the browser: builds it with the form (checked
by the schema beside each field, the JSON editor and a protocol file following), previews it,
opens it, watches a participant play it through on the monitor's funnel, closes it, sees a new
arrival refused, opens the report and downloads the archive."""

from __future__ import annotations

import io
import json
import zipfile
from concurrent.futures import ThreadPoolExecutor

import pytest
from playwright.sync_api import Page, expect

from bots.driver import Simulation, policy_named, simulate
from bots.seed import seed_finished_participants
from tests.browser.conftest import Shots, enter_study, play_block, start_server
from tests.conftest import ADMIN_TOKEN

pytestmark = pytest.mark.browser

ITEM = ("trust", "I would trust this opponent in a real corridor.")
#: The first report starts the fork server and its imports of the analysis: 2-4 s on an idle
#: machine, 17 s measured with both cores busy (speed is the benchmark's business, not this).
REPORT_MS = 90_000


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("console"), blocks={"rounds": 2})
    yield server
    server.stop()


def field(page: Page, path: str):
    return page.locator(f"[data-path='{path}']")


def problem(page: Page, place: str):
    return page.locator(f"[data-problem='{place}']")


def build_the_study(page: Page, thanks: str, shots: Shots) -> dict:
    """Fills the form as an experimenter would; returns the protocol the page holds."""
    page.click("[data-new-study]")
    expect(field(page, "blocks.rounds")).to_have_value("100")  # the default protocol
    field(page, "name").fill("console study")
    field(page, "blocks.rounds").fill("2")
    field(page, "practice.rounds").fill("0")
    field(page, "timing.outcome_seconds").fill("0.3")
    page.click("[data-item-add]")
    page.locator("[data-item-part=key]").last.fill(ITEM[0])
    page.locator("[data-item-part=text]").last.fill(ITEM[1])
    page.locator("[data-item-move='5'][data-step='-1']").click()  # reorder: above humanness
    field(page, "completion.code").fill("CONSOLE-OK")
    field(page, "completion.redirect_url").fill(thanks + "?cc={code}")
    expect(page.locator("[data-check]")).to_contain_text("Ready: a valid protocol")

    # A bad value: the schema's message beside the field.
    field(page, "timing.turn_seconds").fill("0")
    expect(problem(page, "timing.turn_seconds")).to_have_text("Input should be greater than 0")
    expect(page.locator("[data-check]")).to_contain_text("1 problem to fix")
    shots.take(page.locator("#builder"), "console-form")
    page.click("[data-create]")  # refused while a problem stands ...
    expect(page.locator("[data-builder-error]")).to_have_text(
        "Fix the problems shown beside the fields first."
    )
    field(page, "timing.turn_seconds").fill("5")
    expect(problem(page, "timing.turn_seconds")).to_have_text("")
    expect(page.locator("[data-check]")).to_contain_text("Ready: a valid protocol")
    expect(page.locator("[data-builder-error]")).to_have_text("")  # ... and the refusal goes

    # A text that states a number the settings contradict: a warning beside it, not a problem;
    # the default texts name the settings by placeholder, so they never contradict them.
    expect(page.locator(".warned")).to_have_count(0)
    expect(page.locator("[data-check]")).to_contain_text("needs about 6 minutes (at most 8")
    instructions = field(page, "texts.instructions")
    written = instructions.input_value()
    assert "{turn_seconds} seconds" in written
    instructions.fill(written.replace("{turn_seconds} seconds", "5 seconds"))
    field(page, "timing.turn_seconds").fill("3")
    warning = 'Check: "5 seconds": a step has 3 s'
    expect(problem(page, "texts.instructions")).to_contain_text(warning)
    expect(page.locator("[data-check]")).to_contain_text("1 number in the texts")
    instructions.fill(written)
    field(page, "timing.turn_seconds").fill("5")
    expect(page.locator(".warned")).to_have_count(0)

    # Age range and gender options in the form, not only in the JSON.
    field(page, "demographics.min_age").fill("21")
    field(page, "demographics.genders").fill("Woman\nMan\n\nAnother")

    # The JSON view is the same protocol: edited there, the form follows.
    page.locator(".advanced summary").click()
    protocol = json.loads(page.locator("[data-json]").input_value())
    assert protocol["blocks"]["rounds"] == 2 and protocol["practice"]["rounds"] == 0
    assert [i["key"] for i in protocol["survey"]["items"]][-2:] == ["trust", "humanness"]
    assert protocol["demographics"]["min_age"] == 21
    assert protocol["demographics"]["genders"] == ["Woman", "Man", "Another"]
    protocol["participation"]["id_required"] = True
    page.locator("[data-json]").fill(json.dumps(protocol))
    expect(field(page, "participation.id_required")).to_be_checked()

    # Downloaded as a file, it is that protocol; uploaded again, the form shows it.
    with page.expect_download() as download:
        page.click("[data-download-draft]")
    saved = json.loads(open(download.value.path()).read())  # noqa: SIM115 - Playwright's file
    assert saved == protocol
    field(page, "name").fill("changed")
    page.set_input_files(
        "[data-upload]",
        files=[
            {"name": "p.json", "mimeType": "application/json", "buffer": json.dumps(saved).encode()}
        ],
    )
    expect(field(page, "name")).to_have_value("console study")
    return saved


def test_an_experimenter_runs_a_study_from_the_browser(page: Page, server, shots):
    s = server
    errors = []
    page.on("pageerror", errors.append)
    page.set_viewport_size({"width": 1200, "height": 900})
    thanks = f"{s.base}/thanks.html"
    page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
    protocol = build_the_study(page, thanks, shots)

    # Preview: the participant's pages of the draft, in a throwaway study of its own.
    with page.expect_popup() as opened:
        page.click("[data-preview]")
    preview = opened.value
    expect(preview.locator("[data-preview]")).to_be_visible()
    expect(preview.locator("h2")).to_have_text("Information and consent")
    preview_code = preview.url.split("study=")[1]
    preview.close()
    listed = s.admin.get("/api/admin/studies").json()
    assert preview_code not in {study["code"] for study in listed} and len(listed) == 1

    page.click("[data-create]")
    expect(page.locator("[data-studies] tbody tr")).to_have_count(2)
    code = s.admin.get("/api/admin/studies").json()[-1]["code"]
    expect(page.locator("[data-monitor-title]")).to_have_text(code)
    assert s.admin.get(f"/api/admin/studies/{code}/protocol.json").json() == protocol

    # A participant plays it through (the link must carry the id now: id_required).
    player = page.context.browser.new_context().new_page()  # the participant's own browser
    player.on("pageerror", errors.append)
    player.route(f"{thanks}*", lambda route: route.fulfill(body="<h1>Thanks</h1>"))
    link = "&PROLIFIC_PID=console-1&SESSION_ID=se-1"
    enter_study(player, s.base, code, "31", "Woman", query=link)
    for block in (1, 2, 3):
        play_block(player)
        expect(player.locator("h2")).to_have_text(f"About opponent {block} of 3")
        items = player.locator("fieldset.likert")
        expect(items).to_have_count(6)
        expect(items.nth(4)).to_contain_text(ITEM[1])
        for item in items.all():
            item.locator("label").nth(3).click()
        player.keyboard.press("Enter")
    expect(player.locator("h2")).to_have_text("Debrief")
    expect(player.locator("[data-test=debrief-code]")).to_have_text(
        s.admin.get(f"/api/admin/studies/{code}/monitor").json()["participants"][0][
            "participant_id"
        ]
    )
    player.keyboard.press("Enter")
    expect(player.locator("[data-test=completion-code]")).to_have_text("CONSOLE-OK")

    # Meanwhile, the monitor's funnel reaches "finished".
    finished = page.locator("[data-funnel] [data-step=finished] [data-test=reached]")
    expect(finished).to_have_text("1", timeout=8000)
    expect(page.locator("[data-funnel] [data-step=block3] [data-test=reached]")).to_have_text("1")
    player.wait_for_url(f"{thanks}?cc=CONSOLE-OK", timeout=10000)  # the redirect, by itself

    # A finisher who lost the redirect comes back through the platform's link: their
    # completion page again, in a browser of their own, without consenting again.
    again = page.context.browser.new_context().new_page()
    again.route(f"{thanks}*", lambda route: route.fulfill(body="<h1>Thanks</h1>"))
    again.goto(f"{s.base}/?study={code}{link}")
    expect(again.locator("[data-test=completion-code]")).to_have_text("CONSOLE-OK")
    again.context.close()

    # The monitor names them by their recruitment id, and finds them by it.
    expect(page.locator("[data-monitor] [data-test=recruitment-id]")).to_have_text(["console-1"])
    page.locator("[data-participant-search]").fill("nobody-like-this")
    expect(page.locator("[data-monitor] tbody tr")).to_have_count(0)
    page.locator("[data-participant-search]").fill("CONSOLE-1")
    expect(page.locator("[data-monitor] tbody tr")).to_have_count(1)

    # Close it: a new arrival is refused, with the reason.
    page.once("dialog", lambda dialog: dialog.accept())
    page.click("[data-set-status=closed]")
    expect(page.locator("[data-status]")).to_have_text("Closed")
    # Refused on the first page, before a consent is read and agreed for nothing.
    late = page.context.browser.new_context().new_page()
    with late.expect_response("**/arrivals") as answer:
        late.goto(f"{s.base}/?study={code}&PROLIFIC_PID=console-2")
    assert answer.value.status == 409
    expect(late.locator("[data-test=refused]")).to_have_text("You cannot take part")
    expect(late.locator("[data-test=agree]")).to_have_count(0)
    expect(late.locator("#page")).to_contain_text("This study has closed")

    # The report (it needs more than one participant: a dozen more, seeded) and the archive.
    seed_finished_participants(f"sqlite:///{s.db}", code, 12, seed=5)
    with page.expect_popup() as opened:
        page.click("[data-open-report]")
    report = opened.value
    expect(report.locator("h1")).to_have_text(f"console study (study {code})", timeout=REPORT_MS)
    expect(report.locator("body")).to_contain_text("13 participants")
    assert report.locator("img").count() >= 3
    margin = report.evaluate("getComputedStyle(document.body).margin")
    assert margin == "0px", "the report's stylesheet applies (a browser's own body margin is 8px)"
    report.close()

    with page.expect_download() as download:
        page.click("[data-download-archive]")
    assert download.value.suggested_filename == f"corridor-{code}.zip"
    with zipfile.ZipFile(download.value.path()) as archive:
        files = {n.split("/", 1)[1]: archive.read(n) for n in archive.namelist()}
    assert set(files) == {
        "rounds.csv", "turns.csv", "surveys.csv", "participants.csv", "analysis/rounds.csv",
        "analysis/surveys.csv", "analysis/funnel.csv", "protocol.json", "opponents.json",
        "withdrawals.csv", "README.md", "SHA256SUMS",
    }  # fmt: skip
    assert json.loads(files["protocol.json"]) == protocol
    rounds = files["rounds.csv"].decode().splitlines()
    assert len(rounds) == 1 + 13 * 6
    assert b"trust" in files["surveys.csv"]
    assert b"corridor analyze report --rounds analysis/rounds.csv" in files["README.md"]
    participants = io.StringIO(files["participants.csv"].decode()).read()
    assert "console-1" not in participants and "prolific_pid" not in participants  # de-identified
    page.check("[data-include-identifiers]")  # on request, with the ids
    with page.expect_download() as download:
        page.click("[data-download-archive]")
    with zipfile.ZipFile(download.value.path()) as archive:
        [name] = [n for n in archive.namelist() if n.endswith("/participants.csv")]
        participants = archive.read(name).decode()
    assert "console-1" in participants and "console-2" not in participants
    assert not errors


@pytest.fixture
def busy_server(tmp_path):
    """A study under way: 40 finished participants (20 rounds a block, seeded), three more in
    the consent, practice and block 2 steps, and one withdrawn."""
    s = start_server(tmp_path / "busy", blocks={"rounds": 20}, practice={"rounds": 2})
    seed_finished_participants(f"sqlite:///{s.db}", s.study, 40, seed=7)
    yield s
    s.stop()


def test_the_monitor_shows_funnel_balance_and_success_over_rounds(page: Page, busy_server, shots):
    s = busy_server

    def enrol(pid):
        r = s.admin.post(
            f"/api/studies/{s.study}/participants",
            json={"consent": True, "url_params": {"PROLIFIC_PID": pid}},
        )
        return {"Authorization": f"Bearer {r.json()['token']}"}, r.json()["state"]["participant_id"]

    enrol("waiting")
    practising, _ = enrol("practising")
    for path in ("/api/participant/demographics", "/api/participant/instructions"):
        body = {"age": 30, "gender": "Female"} if "demographics" in path else None
        assert s.admin.post(path, json=body, headers=practising).status_code == 200
    _, gone = enrol("gone")
    s.admin.request("DELETE", f"/api/admin/studies/{s.study}/participants/{gone}")

    page.set_viewport_size({"width": 1200, "height": 1620})
    page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
    funnel = page.locator("[data-funnel]")
    expect(funnel.locator("[data-step=enrolled] [data-test=reached]")).to_have_text("43")
    expect(funnel.locator("[data-step=practice] [data-test=reached]")).to_have_text("41")
    expect(funnel.locator("[data-step=finished] [data-test=reached]")).to_have_text("40")
    expect(funnel.locator("[data-step=enrolled]")).to_contain_text("1 here now · 1 withdrawn")
    orders = page.locator("[data-balance] tbody").first.locator("tr")
    expect(orders).to_have_count(6)
    counts = sorted(int(r.locator(".count").inner_text()) for r in orders.all())
    assert sum(counts) == 40 and counts[-1] - counts[0] <= 1  # the seeder's orders: balanced
    plot = page.locator("[data-plot] svg")
    for condition in ("collaboration", "competition"):
        lines = plot.locator(f"[data-condition={condition}] polyline")
        expect(lines).to_have_count(3)
        points = lines.first.get_attribute("points").split()
        assert len(points) == 20  # a point per round: 20 rounds a block
        assert all(26 <= float(p.split(",")[1]) <= 194 for p in points)  # rates in 0..1
    shots.take(page, "console-monitor", full_page=False)  # the participants' table goes on

    with page.expect_popup() as opened:
        page.click("[data-open-report]")
    report = opened.value
    expect(report.locator("h1")).to_contain_text(s.study, timeout=REPORT_MS)
    report.set_viewport_size({"width": 1100, "height": 1500})
    shots.take(report, "console-report", full_page=False)


def test_a_pilot_of_three_gets_its_report(page: Page, tmp_path, shots):
    """The report at pilot size (three finishers of a 5-round study), as the console opens it."""
    s = start_server(tmp_path / "pilot", blocks={"rounds": 5}, practice={"rounds": 0})
    try:
        seed_finished_participants(f"sqlite:///{s.db}", s.study, 3, seed=11)
        page.set_viewport_size({"width": 1200, "height": 900})
        page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
        expect(page.locator("[data-funnel] [data-step=finished] [data-test=reached]")).to_have_text(
            "3"
        )
        with page.expect_popup() as opened:
            page.click("[data-open-report]")
        report = opened.value
        expect(report.locator("h1")).to_contain_text(s.study, timeout=REPORT_MS)
        expect(report.locator("body")).to_contain_text("3 participants")
        report.set_viewport_size({"width": 1100, "height": 1500})
        shots.take(report, "report-3-participants")
    finally:
        s.stop()


def test_the_monitor_pays_bonuses_imports_statuses_tops_up_and_tests(page: Page, tmp_path, shots):
    """The everyday recruitment tasks from the monitor: the bonus file with its total shown
    first, the platform's statuses imported, a study closed at its target topped up, and a
    test run of simulated participants kept apart from the counts."""
    s = start_server(
        tmp_path / "recruit",
        blocks={"rounds": 1, "opponents": ["non_te"]},
        practice={"rounds": 0},
        timing={"outcome_seconds": 0.2},
        participation={"bonus_per_point": 0.5, "target_finished": 3},
    )
    try:
        seed_finished_participants(f"sqlite:///{s.db}", s.study, 2, seed=3)
        sim = Simulation(s.base, s.study, 1, policy_named("non_te_one"), time_scale=0.0,
                         simulated=False)  # fmt: skip
        with ThreadPoolExecutor(1) as pool:  # Playwright's loop runs in this thread
            records, _ = pool.submit(simulate, sim).result()  # the third finisher: closes it
        assert records[0].errors == []
        page.set_viewport_size({"width": 1200, "height": 1400})
        page.goto(f"{s.base}/admin.html#token={ADMIN_TOKEN}")
        expect(page.locator("[data-status]")).to_have_text("Closed")

        bonus = s.admin.get(f"/api/admin/studies/{s.study}/bonus").json()
        summary = page.locator("[data-test=bonus-summary]")
        expect(summary).to_contain_text(f"3 finishers, total {bonus['total']:.2f}")
        with page.expect_download() as download:
            page.click("[data-download-bonus]")
        saved = open(download.value.path()).read()  # noqa: SIM115 - Playwright's file
        assert saved == s.admin.get(f"/api/admin/studies/{s.study}/export/bonus.csv").text
        assert saved.startswith("participant_id,amount\n") and saved.count("\n") == 4

        monitor = s.admin.get(f"/api/admin/studies/{s.study}/monitor").json()
        returned = monitor["participants"][0]["recruitment_id"]
        export = f"Participant id,Status\n{returned},RETURNED\nnot-here,TIMED-OUT\n"
        page.set_input_files(
            "[data-import-statuses]",
            files=[{"name": "prolific.csv", "mimeType": "text/csv", "buffer": export.encode()}],
        )
        note = page.locator("[data-recruitment-note]")
        expect(note).to_contain_text("1 participants marked (1 RETURNED); 1 ids of the file")
        expect(page.locator("[data-monitor] tbody tr").first).to_contain_text("RETURNED")

        page.locator("[data-new-target]").fill("5")
        page.click("[data-raise-target]")
        expect(page.locator("[data-status]")).to_have_text("Open")
        expect(note).to_contain_text("Target: 5 finished participants; the study is open again")

        page.locator("[data-test-count]").fill("2")
        page.click("[data-run-test]")
        expect(note).to_contain_text("2 simulated participants are playing")
        tags = page.locator("[data-monitor] tbody .tag", has_text="simulated")
        expect(tags).to_have_count(2, timeout=30000)
        page.uncheck("[data-include-simulated]")
        expect(tags).to_have_count(0)
        expect(page.locator("[data-monitor-summary]")).to_contain_text("(2 simulated left out)")
        shots.take(page, "console-recruitment", full_page=False)
    finally:
        s.stop()


def run(page: Page, module: str, body: str, arg=None):
    """``body`` with ``m`` the imported module, in the page as the console runs it."""
    return page.evaluate(
        f"async (arg) => {{ const m = await import('/js/{module}'); {body} }}",
        arg,
    )


SHIPPED = [
    {"agent_type": t, "seed": k, "sha256": f"{t}-{k}"} for t in ("non_te", "pos_te") for k in (0, 1)
]


def test_the_form_logic_keeps_the_protocols_spelling(page: Page, server):
    page.goto(f"{server.base}/admin.html")
    chosen = run(
        page,
        "protocol.js",
        """const draft = {opponents: {non_te: {artefacts: "shipped"}}};
           const all = m.artefactOptions(draft, "non_te", arg);
           const one = m.chooseArtefacts(draft, "non_te", all, ["non_te-1"]);
           const both = m.chooseArtefacts(one, "non_te", m.artefactOptions(one, "non_te", arg),
                                          ["non_te-0", "non_te-1"]);
           const file = {opponents: {pos_te: {artefacts: ["pos.npz"]}}};
           const fileOptions = m.artefactOptions(file, "pos_te", arg);
           return [all.map((o) => o.checked), one.opponents.non_te.artefacts,
                   both.opponents.non_te.artefacts, fileOptions.map((o) => [o.ref, o.checked]),
                   m.chooseArtefacts(file, "pos_te", fileOptions, ["pos_te-0", "pos_te-1",
                                     "pos.npz"]).opponents.pos_te.artefacts,
                   m.chooseOpponentTypes({blocks: {}}, ["neg_te", "non_te"]).blocks.opponents,
                   m.chooseOpponentTypes({blocks: {opponents: ["adaptive", "pos_te"]}},
                                         ["pos_te", "non_te"]).blocks.opponents];""",
        SHIPPED,
    )
    assert chosen == [
        [True, True],
        ["non_te-1"],
        "shipped",  # every shipped seed again: the default's spelling
        [["pos_te-0", False], ["pos_te-1", False], ["pos.npz", True]],
        ["pos_te-0", "pos_te-1", "pos.npz"],  # a file besides: a list
        ["non_te", "neg_te"],  # the usual order
        ["non_te", "pos_te", "adaptive"],  # an adaptive block (set in the JSON) is kept
    ]
    items = run(
        page,
        "protocol.js",
        """let d = {survey: {items: [{key: "a", text: "A"}, {key: "item_2", text: ""}]}};
           const keys = (x) => m.surveyItems(x).map((i) => i.key);
           const added = m.addItem(d);
           const up = m.moveItem(added, 2, -1);
           return [keys(added), keys(up), keys(m.moveItem(up, 0, -1)),
                   keys(m.removeItem(up, 0)), m.editItem(d, 1, "text", "B").survey.items[1].text,
                   d.survey.items[1].text,
                   m.parseValue({kind: "integer", nullable: true}, " "),
                   m.parseValue({kind: "text", nullable: true}, ""),
                   m.parseValue({kind: "number"}, "2.5"),
                   m.setPath({a: {b: 1, c: 2}}, "a.b", 3)];""",
    )
    assert items == [
        ["a", "item_2", "item_3"],  # a key not taken yet
        ["a", "item_3", "item_2"],
        ["a", "item_3", "item_2"],  # past the top: as it was
        ["item_3", "item_2"],
        "B",
        "",  # the draft itself is not changed
        None,
        None,
        2.5,
        {"a": {"b": 3, "c": 2}},
    ]
    places = run(
        page,
        "protocol.js",
        """const byPlace = m.problemsByPlace(arg, new Set(["blocks.rounds", "opponents.pos_te"]));
           return Object.fromEntries(byPlace);""",
        [
            {"field": "blocks.rounds", "message": "too small"},
            {"field": "opponents.pos_te.artefacts", "message": "missing"},
            {"field": "colour", "message": "extra"},
            {"field": "", "message": "whole"},
        ],
    )
    assert places == {
        "blocks.rounds": ["too small"],
        "opponents.pos_te": ["opponents.pos_te.artefacts: missing"],
        "": ["colour: extra", "whole"],
    }


def test_the_monitor_logic_pools_rounds_into_stretches(page: Page, server):
    page.goto(f"{server.base}/admin.html")
    cells = [
        {"opponent": "non_te", "condition": "collaboration", "round_index": r, "rounds": 2,
         "successes": s}
        for r, s in ((1, 2), (2, 0), (3, 1), (41, 1))
    ]  # fmt: skip
    series = run(
        page,
        "monitor.js",
        "return m.successSeries(arg, 20);",
        {"rounds": 41, "opponents": ["non_te", "pos_te"], "cells": cells},
    )
    assert series["width"] == 3  # 41 rounds in about 20 stretches
    line = series["series"]["collaboration"][0]
    assert [(p["first"], p["last"], p["rounds"], p["successes"]) for p in line["points"]] == [
        (1, 3, 6, 3),
        (40, 41, 2, 1),  # the last stretch stops at the block's end
    ]
    assert series["series"]["competition"][0]["points"] == []
    assert series["series"]["collaboration"][1]["label"] == "Pos-TE"
    rows = run(
        page,
        "monitor.js",
        "return [m.funnelRows(arg), m.balanceRows(['a', 'b'], {'b|a': 3})];",
        [
            {"step": "enrolled", "reached": 4, "active": 1, "abandoned": 0, "withdrawn": 1,
             "finished": 0},
            {"step": "block1", "reached": 2, "active": 0, "abandoned": 1, "withdrawn": 0,
             "finished": 0},
            {"step": "finished", "reached": 1, "active": 0, "abandoned": 0, "withdrawn": 0,
             "finished": 1},
        ],
    )  # fmt: skip
    funnel, balance = rows
    assert [(r["label"], r["further"]) for r in funnel] == [
        ("Enrolled (consented)", 2),
        ("Block 1", 1),
        ("Finished", 0),
    ]
    assert funnel[0]["share"] == {
        "further": 0.5, "active": 0.25, "abandoned": 0, "withdrawn": 0.25, "finished": 0
    }  # fmt: skip
    assert balance == {
        "rows": [
            {"order": ["a", "b"], "label": "a → b", "finished": 0},
            {"order": ["b", "a"], "label": "b → a", "finished": 3},
        ],
        "spread": 3,
    }


def test_the_monitor_logic_of_human_blocks(page: Page, server):
    """A protocol naming `human` twice has three block orders, not six; the lobby's rows (who
    waits, longest first, the pairs latest first, the rule said)."""
    page.goto(f"{server.base}/admin.html")
    rows = run(
        page,
        "monitor.js",
        "return m.balanceRows(['human', 'human', 'non_te'], {'human|non_te|human': 2});",
    )
    assert [r["label"] for r in rows["rows"]] == [
        "Human → Human → Non-TE",
        "Human → Non-TE → Human",
        "Non-TE → Human → Human",
    ]
    assert [r["finished"] for r in rows["rows"]] == [0, 2, 0] and rows["spread"] == 2

    def block(k, waiting, pairs, agent=0, waits=0, mean=None, longest=None):
        return {"block": k, "waiting": waiting, "pairs_made": len(pairs), "pairs": pairs,
                "fallbacks": {"agent": agent, "skipped": 0, "partner_lost": 1, "left": 2,
                              "idle": 0}, "waits": waits, "mean_wait_seconds": mean,
                "max_wait_seconds": longest}  # fmt: skip

    def pair(k, made, codes, state="playing"):
        return {"block": k, "made_at": made, "participant_ids": codes, "state": state}

    lobby = {
        "max_wait_seconds": 120.0, "lobby_idle_seconds": 10.0, "fallback": "pos_te",
        "blocks": [
            block(1, [{"participant_id": "w1", "waited_seconds": 64.4, "silent": False},
                      {"participant_id": "w2", "waited_seconds": 3.0, "silent": True}],
                  [pair(1, "2026-01-01T10:00:00Z", ["a", "b"], "finished")],
                  agent=1, waits=3, mean=20.46, longest=59.6),
            block(2, [], [pair(2, "2026-01-01T10:05:00Z", ["a", None], "withdrawn")]),
        ],
    }  # fmt: skip
    view = run(page, "monitor.js", "return m.lobbyView(arg);", lobby)
    first, second = view["rows"]
    assert first["waiting"] == [
        {"code": "w1", "waited": "64 s", "silent": False},
        {"code": "w2", "waited": "3 s", "silent": True},
    ]
    assert (first["pairs"], first["agent"], first["lost"], first["left"]) == (1, 1, 1, 2)
    assert (first["mean"], first["longest"], second["mean"]) == ("20 s", "60 s", "–")
    assert [(p["block"], p["codes"], p["state"]) for p in view["pairs"]] == [
        (2, ["a", "(withdrawn)"], "withdrawn"),  # the latest first
        (1, ["a", "b"], "finished"),
    ]
    assert (view["waiting"], view["made"]) == (1, 2)  # the silent one is not counted
    assert view["rule"] == (
        "A participant waits up to 120 s for another; then the Pos-TE agent takes the seat. "
        "A waiting page silent for 10 s loses its seat."
    )
    assert run(page, "monitor.js", "return m.lobbyView(arg);", None) is None
    skip = run(page, "monitor.js", "return m.lobbyView(arg).rule;", {**lobby, "fallback": "skip"})
    assert "then the block is skipped." in skip
    # the funnel says who skipped a human block (nobody came, fallback skip)
    funnel = [
        {"step": "enrolled", "reached": 2, "active": 0, "abandoned": 0, "withdrawn": 0,
         "finished": 0, "skipped": 0},
        {"step": "block1", "reached": 2, "active": 1, "abandoned": 0, "withdrawn": 0,
         "finished": 0, "skipped": 1},
        {"step": "finished", "reached": 1, "active": 0, "abandoned": 0, "withdrawn": 0,
         "finished": 1, "skipped": 0},
    ]  # fmt: skip
    shown = run(
        page,
        "monitor.js",
        """const { funnelChart } = await import('/js/charts.js');
           return funnelChart(m.funnelRows(arg));""",
        funnel,
    )
    assert "1 here now · 1 skipped it (nobody came)" in shown
