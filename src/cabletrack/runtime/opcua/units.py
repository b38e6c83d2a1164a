"""Engineering units as OPC UA EUInformation, from the UNECE Recommendation 20 common codes.

OPC UA Part 8 (Data Access), 5.6.3: ``NamespaceUri`` is the UNECE namespace and ``UnitId`` is the
common code as an Int32, one ASCII character a byte, the last character in the lowest byte
('C81' -> 0x433831).

References: OPC Foundation, OPC 10000-8 Data Access, 5.6.3 EUInformation (2022);
UNECE, Recommendation No. 20, Codes for Units of Measure Used in International Trade, Rev. 17 (2021).
"""

from __future__ import annotations

from asyncua import ua

__all__ = ["UNECE_NAMESPACE", "UNITS", "unit_id", "eu_information"]

UNECE_NAMESPACE = "http://www.opcfoundation.org/UA/units/un/cefact"

# symbol -> (UNECE common code, description)
UNITS = {
    "m": ("MTR", "metre"),
    "N": ("NEW", "newton"),
    "deg": ("DD", "degree [unit of angle]"),
    "rad": ("C81", "radian"),
    "s": ("SEC", "second [unit of time]"),
    "m/s": ("MTS", "metre per second"),
    "Hz": ("HTZ", "hertz"),
    "1": ("C62", "one"),
}


def unit_id(code: str) -> int:
    """The UnitId of a UNECE common code (Part 8, 5.6.3). [1]"""
    if not 1 <= len(code) <= 3 or not code.isascii():
        raise ValueError(f"a UNECE common code has 1 to 3 ASCII characters, got {code!r}")
    v = 0
    for c in code:
        v = (v << 8) | ord(c)
    return v


def eu_information(symbol: str) -> ua.EUInformation:
    """The EUInformation of a unit symbol in :data:`UNITS` ('m', 'N', 'deg', 'rad', 's', 'm/s', 'Hz', '1')."""
    try:
        code, text = UNITS[symbol]
    except KeyError:
        raise ValueError(f"unknown unit {symbol!r}; expected one of {', '.join(UNITS)}") from None
    return ua.EUInformation(NamespaceUri=UNECE_NAMESPACE, UnitId=unit_id(code),
                            DisplayName=ua.LocalizedText(symbol, "en"), Description=ua.LocalizedText(text, "en"))
