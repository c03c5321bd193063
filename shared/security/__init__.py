"""What the services trust and how they check it: signed model announcements and API keys.

docs/inference.md ("Threat model") says what is trusted, what is authenticated and why.
"""

from fsnet.shared.security.api_key import api_key_matches
from fsnet.shared.security.signing import (
    AnnouncementRefused,
    SigningKey,
    VerifyKey,
    generate_keypair,
    sign_announcement,
    verify_announcement,
)

__all__ = ["AnnouncementRefused", "SigningKey", "VerifyKey", "api_key_matches", "generate_keypair",
           "sign_announcement", "verify_announcement"]
