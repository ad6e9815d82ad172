; Inno Setup 6 script for AcetaDesk on Windows: a per-user install (no administrator rights), a
; Start-menu entry, "Open with AcetaDesk" for case folders (NAME.acetacase) and CT volume files, and
; an uninstaller. Build steps: packaging/README.md. Compile from the repository root:
;
;   python packaging\write_version.py          (writes packaging\windows\build\version.iss)
;   "C:\Program Files (x86)\Inno Setup 6\ISCC.exe" packaging\windows\acetadesk.iss
;
; The version comes from acetadesk/__init__.py only (through build\version.iss); the bundle is
; dist\AcetaDesk\ as built by PyInstaller from packaging\acetadesk.spec.

#include "build\version.iss"

#define AppName "AcetaDesk"
#define AppId "{{6B1C2D3E-A1CE-4D35-8F1E-ACE7ADE5C001}"
#define Bundle "..\..\dist\AcetaDesk"
#define GuiExe "AcetaDesk.exe"
#define CliExe "acetadesk-cli.exe"
#define CaseProgId "AcetaDesk.Case"
#define VolumeProgId "AcetaDesk.Volume"

[Setup]
AppId={#AppId}
AppName={#AppName}
AppVersion={#AppVersion}
AppVerName={#AppName} {#AppVersion}
AppPublisher=AcetaDesk
VersionInfoVersion={#AppVersionNumeric}
VersionInfoProductVersion={#AppVersion}
; per user: %LOCALAPPDATA%\Programs\AcetaDesk, registry under HKCU, no UAC prompt
PrivilegesRequired=lowest
PrivilegesRequiredOverridesAllowed=commandline
DefaultDirName={autopf}\{#AppName}
DefaultGroupName={#AppName}
DisableProgramGroupPage=yes
UsePreviousAppDir=yes
ArchitecturesAllowed=x64compatible
ArchitecturesInstallIn64BitMode=x64compatible
MinVersion=10.0
OutputDir=..\..\dist
OutputBaseFilename=AcetaDesk-{#AppVersion}-windows-x64-setup
Compression=lzma2/max
SolidCompression=yes
LZMANumBlockThreads=4
WizardStyle=modern
UninstallDisplayIcon={app}\{#GuiExe}
UninstallDisplayName={#AppName} {#AppVersion}
ChangesAssociations=yes
CloseApplications=yes

[Languages]
Name: "en"; MessagesFile: "compiler:Default.isl"
Name: "de"; MessagesFile: "compiler:Languages\German.isl"

[Tasks]
Name: "desktopicon"; Description: "{cm:CreateDesktopIcon}"; GroupDescription: "{cm:AdditionalIcons}"; Flags: unchecked
Name: "associate"; Description: "Open AcetaDesk cases (.acetacase) and CT volumes (.nrrd, .mha, .nii) with AcetaDesk"; GroupDescription: "File associations:"

[Files]
; the two programs, named so the tests can map them to the Linux bundle
Source: "{#Bundle}\{#GuiExe}"; DestDir: "{app}"; Flags: ignoreversion
Source: "{#Bundle}\{#CliExe}"; DestDir: "{app}"; Flags: ignoreversion
Source: "{#Bundle}\NOTICE.md"; DestDir: "{app}"; Flags: ignoreversion
; the slicer and the printer definitions must be there: listed on their own so a bundle without
; them fails to compile instead of installing a program that cannot slice
Source: "{#Bundle}\_internal\engine\CuraEngine.exe"; DestDir: "{app}\_internal\engine"; Flags: ignoreversion
Source: "{#Bundle}\_internal\resources\cura\definitions\ultimaker2_plus.def.json"; DestDir: "{app}\_internal\resources\cura\definitions"; Flags: ignoreversion
Source: "{#Bundle}\_internal\resources\printers\ultimaker2_plus_paper.json"; DestDir: "{app}\_internal\resources\printers"; Flags: ignoreversion
Source: "{#Bundle}\_internal\bundle-manifest.json"; DestDir: "{app}\_internal"; Flags: ignoreversion
; everything else of the bundle
Source: "{#Bundle}\_internal\*"; DestDir: "{app}\_internal"; Excludes: "\engine\CuraEngine.exe,\resources\cura\definitions\ultimaker2_plus.def.json,\resources\printers\ultimaker2_plus_paper.json,\bundle-manifest.json"; Flags: ignoreversion recursesubdirs createallsubdirs

[InstallDelete]
; an update replaces the whole program folder (never the user's cases or data: those live in
; %LOCALAPPDATA%\AcetaDesk and wherever the user saved them)
Type: filesandordirs; Name: "{app}\_internal"

[Icons]
Name: "{autoprograms}\{#AppName}"; Filename: "{app}\{#GuiExe}"; WorkingDir: "{userdocs}"; Comment: "CT of an acetabular fracture to a printable shell"
Name: "{autoprograms}\{#AppName} (sample case)"; Filename: "{app}\{#GuiExe}"; Parameters: "--sample"; WorkingDir: "{userdocs}"
Name: "{autoprograms}\{#AppName} (software rendering)"; Filename: "{app}\{#GuiExe}"; Parameters: "--software-opengl"; WorkingDir: "{userdocs}"; Comment: "For computers without a graphics driver (remote desktop, virtual machine)"
Name: "{autoprograms}\{#AppName} licences"; Filename: "{app}\NOTICE.md"
Name: "{autoprograms}\{#AppName} self-test"; Filename: "{cmd}"; Parameters: "/k ""{app}\{#CliExe}"" --self-test"; WorkingDir: "{userdocs}"
Name: "{autodesktop}\{#AppName}"; Filename: "{app}\{#GuiExe}"; WorkingDir: "{userdocs}"; Tasks: desktopicon

[Registry]
; HKA is HKCU for a per-user install (HKLM when an administrator installs for all users)
; .acetacase: a case is a folder NAME.acetacase\ (acetadesk/case.py); Explorer opens folders itself,
; so the folder gets an "Open with AcetaDesk" verb that shows on .acetacase folders only, and the
; extension a ProgID for anything else named .acetacase (a case dragged onto the icon, a zipped case)
Root: HKA; Subkey: "Software\Classes\Directory\shell\AcetaDesk.OpenCase"; ValueType: string; ValueName: ""; ValueData: "Open with AcetaDesk"; Flags: uninsdeletekey; Tasks: associate
Root: HKA; Subkey: "Software\Classes\Directory\shell\AcetaDesk.OpenCase"; ValueType: string; ValueName: "AppliesTo"; ValueData: "System.FileName:~""*.acetacase"""; Tasks: associate
Root: HKA; Subkey: "Software\Classes\Directory\shell\AcetaDesk.OpenCase"; ValueType: string; ValueName: "Icon"; ValueData: """{app}\{#GuiExe}"",0"; Tasks: associate
Root: HKA; Subkey: "Software\Classes\Directory\shell\AcetaDesk.OpenCase\command"; ValueType: string; ValueName: ""; ValueData: """{app}\{#GuiExe}"" ""%1"""; Tasks: associate
Root: HKA; Subkey: "Software\Classes\.acetacase"; ValueType: string; ValueName: ""; ValueData: "{#CaseProgId}"; Flags: uninsdeletevalue; Tasks: associate
Root: HKA; Subkey: "Software\Classes\{#CaseProgId}"; ValueType: string; ValueName: ""; ValueData: "AcetaDesk case"; Flags: uninsdeletekey; Tasks: associate
Root: HKA; Subkey: "Software\Classes\{#CaseProgId}\DefaultIcon"; ValueType: string; ValueName: ""; ValueData: """{app}\{#GuiExe}"",0"; Tasks: associate
Root: HKA; Subkey: "Software\Classes\{#CaseProgId}\shell\open\command"; ValueType: string; ValueName: ""; ValueData: """{app}\{#GuiExe}"" ""%1"""; Tasks: associate
; CT volumes: offered under "Open with", never taken over as the default program
Root: HKA; Subkey: "Software\Classes\{#VolumeProgId}"; ValueType: string; ValueName: ""; ValueData: "CT volume"; Flags: uninsdeletekey; Tasks: associate
Root: HKA; Subkey: "Software\Classes\{#VolumeProgId}\shell\open\command"; ValueType: string; ValueName: ""; ValueData: """{app}\{#GuiExe}"" ""%1"""; Tasks: associate
Root: HKA; Subkey: "Software\Classes\.nrrd\OpenWithProgids"; ValueType: none; ValueName: "{#VolumeProgId}"; Flags: uninsdeletevalue; Tasks: associate
Root: HKA; Subkey: "Software\Classes\.mha\OpenWithProgids"; ValueType: none; ValueName: "{#VolumeProgId}"; Flags: uninsdeletevalue; Tasks: associate
Root: HKA; Subkey: "Software\Classes\.nii\OpenWithProgids"; ValueType: none; ValueName: "{#VolumeProgId}"; Flags: uninsdeletevalue; Tasks: associate
Root: HKA; Subkey: "Software\Classes\Applications\{#GuiExe}"; ValueType: string; ValueName: "FriendlyAppName"; ValueData: "{#AppName}"; Flags: uninsdeletekey
Root: HKA; Subkey: "Software\Classes\Applications\{#GuiExe}\shell\open\command"; ValueType: string; ValueName: ""; ValueData: """{app}\{#GuiExe}"" ""%1"""

[Run]
Filename: "{app}\{#GuiExe}"; Parameters: "--sample"; Description: "Open AcetaDesk on the sample case"; Flags: nowait postinstall skipifsilent

[UninstallDelete]
; only what the program itself wrote into its folder; the user's data folder
; (%LOCALAPPDATA%\AcetaDesk: job record, settings, logs) and saved cases are kept
Type: filesandordirs; Name: "{app}\_internal\__pycache__"
