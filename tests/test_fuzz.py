"""Bad files (mutated from a corpus) get the project's own error with a message, and leave
no descriptor open; the longer form: ``python tests/fuzz_readers.py --examples 20000``."""

import pytest
from fuzz_readers import CORPUS, FUZZ_EXAMPLES, check, fuzz


def test_the_corpus_reads(tmp_path):
    for name, data in CORPUS.items():
        path = tmp_path / name
        path.write_bytes(data)
        check(path)  # (a DataError would pass check: make sure each really reads)
        from stribeck.core.diagnosis.data import load

        assert len(load(path)["t"]) > 0, name


@pytest.mark.slow
@pytest.mark.filterwarnings("error::ResourceWarning")
def test_mutated_recordings_read_or_are_refused_with_a_data_error(tmp_path):
    fuzz(FUZZ_EXAMPLES, tmp_path)
