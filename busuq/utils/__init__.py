"""The base layer every busuq package may import: argument validation, reading user text
files, atomic writes.

- :mod:`busuq.utils.validation`: the one validator set (``check_number``, ``check_count``,
  ``check_choice``, ``check_pair``) and :data:`~busuq.utils.validation.MASS_RANGE_KG`;
- :mod:`busuq.utils.textio`: UTF-8 user files whose errors name the file, row and byte;
- :mod:`busuq.utils.atomic`: files written through a temporary file in the same folder and
  ``os.replace``.

It imports nothing else of busuq, so ``busuq.envs``, ``busuq.uq`` and ``busuq.estimation``
stay free of the application layer (``tests/test_layers.py`` checks it).
"""
