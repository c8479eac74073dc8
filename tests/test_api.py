"""The flat public API: every advertised name resolves, and the README's snippet runs."""

import importlib

import efb_pin


def test_every_public_name_resolves():
    for name in efb_pin.__all__:
        assert getattr(efb_pin, name) is not None, name
    assert isinstance(efb_pin.__version__, str)


def test_lazy_learning_names_are_the_modules_objects():
    from efb_pin.hierarchy.runtime import run_autonomous
    from efb_pin.run_settings import FeedbackLaw, RunSettings, UpperTiming

    assert efb_pin.RunSettings is RunSettings
    assert efb_pin.FeedbackLaw is FeedbackLaw and efb_pin.UpperTiming is UpperTiming
    assert efb_pin.run_autonomous is run_autonomous


def test_unknown_attribute_is_an_attribute_error():
    try:
        efb_pin.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("expected AttributeError")


def test_cli_and_demo_modules_import():
    for mod in ("efb_pin.cli", "efb_pin.demo", "efb_pin.study", "efb_pin.viz"):
        importlib.import_module(mod)
    parser = importlib.import_module("efb_pin.cli").build_parser()
    args = parser.parse_args(["demo", "--char", "B", "--model", "lstm", "--feedback-mode", "two_pass"])
    assert (args.char, args.model, args.feedback_mode) == ("B", "lstm", "two_pass")
