"""The README tells the truth about the two commands, the node parameters and the topics."""

import os

from hipbi_ros.nodes import params, topics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def readme() -> str:
    with open(os.path.join(ROOT, "README.md")) as f:
        return f.read()


def test_readme_gives_the_two_commands_and_ci_calls_the_test_one():
    text = readme()
    assert "make demo" in text and "make test" in text
    with open(os.path.join(ROOT, ".ci", "run")) as f:
        assert "make test" in f.read()


def test_every_node_parameter_is_documented():
    text = readme()
    missing = [n for n in params.NODE_PARAMETERS if f"`{n}`" not in text]
    assert not missing, f"README lacks node parameters {missing}"
    assert params.markdown_table() in text, "regenerate: python -m hipbi_ros.nodes.params"


def test_every_topic_is_documented():
    text = readme()
    names = [v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str)]
    missing = [n for n in names if f"`{n}`" not in text]
    assert not missing, f"README lacks topics {missing}"
