"""``softraster batch``: a corpus of images from a manifest, on local processes or a Dask cluster.

* :mod:`~softraster.batch.manifest` expands a TOML manifest (scenes crossed with sweeps) into
  entries with stable ids;
* :mod:`~softraster.batch.task` is the one task function (an entry's scene -> its files'
  bytes, or a cross-check verdict), run on the workers;
* :mod:`~softraster.batch.executors` runs those tasks on local worker processes or on a
  ``dask.distributed`` cluster;
* :mod:`~softraster.batch.corpus` writes the corpus and its ``index.json`` (resumable), and
  cross-checks a folder of images against it.
"""

from .corpus import check_corpus, render_corpus
from .executors import DaskExecutor, LocalExecutor, usable_cores
from .manifest import Entry, Manifest, load_manifest, parse_manifest
from .task import Options

__all__ = ["DaskExecutor", "Entry", "LocalExecutor", "Manifest", "Options", "check_corpus", "load_manifest",
           "parse_manifest", "render_corpus", "usable_cores"]
