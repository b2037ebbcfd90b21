import csv
import io
import json
from dataclasses import fields

from beliefbot.behaviors.records import Record
from beliefbot.behaviors.scoring import RunSummary
from beliefbot.behaviors.tables import fmt_value, html_table, markdown_table, print_table, runs_csv, text_table

#: two rows: a string to pad and to escape, an integer, a float and a missing value
ROWS = [{"condition": "grid 10", "runs": 2, "error_m": 0.123456},
        {"condition": "a<b & c", "runs": 10, "error_m": None}]


def test_a_text_table_pads_each_column_to_its_widest_cell_two_spaces_apart(capsys):
    expected = ("condition  runs  error_m\n"
                "grid 10    2     0.123  \n"
                "a<b & c    10    -      \n")
    assert text_table(ROWS, fmt_value) == expected
    print_table(ROWS, fmt_value)
    assert capsys.readouterr().out == expected


def test_a_markdown_table_has_a_header_its_rule_and_a_line_per_row():
    assert markdown_table(ROWS, fmt_value) == ("| condition | runs | error_m |\n"
                                               "|---|---|---|\n"
                                               "| grid 10 | 2 | 0.123 |\n"
                                               "| a<b & c | 10 | - |\n")


def test_an_html_table_escapes_every_cell_and_key():
    rows = [{"<key>": "x"}, {"<key>": "a<b & c"}]
    assert html_table(rows, fmt_value) == ("<table>\n<tr><th>&lt;key&gt;</th></tr>\n<tr><td>x</td></tr>\n"
                                           "<tr><td>a&lt;b &amp; c</td></tr>\n</table>")


def test_no_rows_make_an_empty_table_in_every_form(capsys):
    assert text_table([], fmt_value) == markdown_table([], fmt_value) == html_table([], fmt_value) == ""
    print_table([], fmt_value)
    assert capsys.readouterr().out == ""


def test_cells_say_rates_as_percentages_and_floats_to_three_digits():
    assert fmt_value("converged_by_30", 0.75) == "75%" and fmt_value("recovered_within_40", 1.0) == "100%"
    assert fmt_value("converged_by_30", 3) == "3"  # a count of runs, not a rate
    assert fmt_value("error_m", 1234.5) == "1.23e+03" and fmt_value("error_m", 0.0004567) == "0.000457"
    assert fmt_value("error_m", float("nan")) == "nan" and fmt_value("error_m", None) == "-"
    assert fmt_value("label", "grid 10") == "grid 10"


def test_runs_csv_has_a_row_per_run_with_its_fields_summary_and_error():
    summary = RunSummary(updates=9, converged_update=3, kidnap_update=None, recovered_update=None,
                         updates_to_recover=None, final_error_m=0.25, final_error_rad=0.5, mean_error_m=0.75,
                         degenerate_updates=0)
    ok = Record("c000-s0000", "fine", 0, 0, {"grid": [8, 8, 8], "sensor": {"sigma_m": 0.3, "model": "gauss"}}, {},
                "ok", None, summary, ())
    failed = Record("c001-s0000", "broken, really", 1, 0, {"steps": 4}, {}, "failed", "SensorModelError: gone",
                    None, ())
    rows = list(csv.reader(io.StringIO(runs_csv([ok, failed]))))
    summary_keys = [f.name for f in fields(RunSummary)]
    assert rows[0] == ["run", "condition", "seed", "status", "grid", "sensor", "steps", *summary_keys, "error"]
    assert len(rows) == 3
    first = dict(zip(rows[0], rows[1]))
    assert (first["grid"], first["steps"], first["error"]) == ("8x8x8", "", "")
    assert json.loads(first["sensor"]) == {"model": "gauss", "sigma_m": 0.3}
    assert first["sensor"] == '{"model": "gauss", "sigma_m": 0.3}'  # sorted keys: the same text whatever the order
    assert (first["updates"], first["final_error_m"], first["kidnap_update"]) == ("9", "0.25", "")
    second = dict(zip(rows[0], rows[2]))
    assert (second["condition"], second["status"], second["steps"]) == ("broken, really", "failed", "4")
    assert second["error"] == "SensorModelError: gone" and all(second[k] == "" for k in summary_keys)


def test_the_commands_import_path_is_the_same_printer():
    from beliefbot.behaviors import tables
    from beliefbot.tools import tables as tool_tables
    assert tool_tables.print_table is tables.print_table and tool_tables.text_table is tables.text_table
