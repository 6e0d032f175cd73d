# CasADi as Any for mypy: its generated stubs type every operand as a union of a dozen types
# and reject mixed SX/MX arithmetic that CasADi accepts. We type-check our use of it.
from typing import Any

def __getattr__(name: str) -> Any: ...
