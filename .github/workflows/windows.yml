# The Windows installer, built and checked on a hosted Windows runner.
#
# Python 3.11 x64, the project with its bundle extra, CuraEngine and the Cura definitions from the
# Cura 4.13.1 release, Mesa's software OpenGL, PyInstaller with packaging/acetadesk.spec, Inno Setup
# with packaging/windows/acetadesk.iss; then the installer is installed as a user would and the
# installed program's --version and --self-test must pass. The installer is the artifact.
#
# Every file downloaded from outside PyPI is pinned by version and SHA-256 (packaging/windows/fetch.py
# refuses a mismatch, and refuses a hash written as UNPINNED after printing the one it computed);
# the actions are pinned by commit. tests/packaging/test_windows_workflow.py checks both on Linux.
# What of this has and has not run: packaging/README.md, "Windows (CI)".
name: windows

on:
  workflow_dispatch:
  push:
    tags: ["v*"]
  pull_request:
    paths:
      - "packaging/**"
      - ".github/workflows/windows.yml"
      - "pyproject.toml"

permissions:
  contents: read

concurrency:
  group: windows-${{ github.ref }}
  cancel-in-progress: true

jobs:
  installer:
    runs-on: windows-2022
    timeout-minutes: 90
    defaults:
      run:
        shell: pwsh
    env:
      DOWNLOADS: ${{ github.workspace }}\build\downloads
      PYTHONUTF8: "1"
    steps:
      - name: Check out
        uses: actions/checkout@b4ffde65f46336ab88eb53be808477a3936bae11 # v4.1.1

      - name: Python 3.11 x64
        uses: actions/setup-python@0a5c61591373683505ea898e09a3ea4f39ef2b9c # v5.0.0
        with:
          python-version: "3.11"
          architecture: x64

      - name: Install AcetaDesk with the bundle extra
        run: |
          python -m pip install --upgrade "pip==24.0"
          python -m pip install -e ".[bundle]"
          New-Item -ItemType Directory -Force dist | Out-Null
          python -m pip freeze --exclude-editable | Out-File -Encoding utf8 dist\pip-freeze.txt
          python -m acetadesk --version

      # ---- downloads: version in the name, SHA-256 checked before use ----------------------------
      - name: "Download: Ultimaker Cura 4.13.1 (CuraEngine and its definitions)"
        env:
          DOWNLOAD_VERSION: "4.13.1"
          DOWNLOAD_URL: https://github.com/Ultimaker/Cura/releases/download/4.13.1/Ultimaker_Cura-4.13.1-amd64.exe
          # as published in the Chocolatey package cura-new (basictheprogram/chocolatey-cura-new,
          # tools/chocolateyinstall.ps1, checksum64); Ultimaker publishes no checksum for 4.13.1
          DOWNLOAD_SHA256: 8de0c18a61a29cac9cbcd5b6d1db1de925f3ea36d67d50e0aabef81d66a91538
        run: python packaging\windows\fetch.py $env:DOWNLOAD_URL $env:DOWNLOAD_SHA256 "$env:DOWNLOADS\cura-$env:DOWNLOAD_VERSION.exe"

      - name: "Download: Mesa 23.0.0 for Windows (mesa-dist-win, software OpenGL)"
        env:
          DOWNLOAD_VERSION: "23.0.0"
          DOWNLOAD_URL: https://github.com/pal1000/mesa-dist-win/releases/download/23.0.0/mesa3d-23.0.0-release-msvc.7z
          # as pinned by SFML (SFML/SFML, cmake/Mesa3D.cmake, MESA3D_SHA256)
          DOWNLOAD_SHA256: fef8a643689414a70347ae8027d24674defd85e8d6428c8a9d4145bb3f44a3b0
        run: python packaging\windows\fetch.py $env:DOWNLOAD_URL $env:DOWNLOAD_SHA256 "$env:DOWNLOADS\mesa-$env:DOWNLOAD_VERSION.7z"

      - name: "Download: Inno Setup 6.5.4"
        env:
          DOWNLOAD_VERSION: "6.5.4"
          DOWNLOAD_URL: https://files.jrsoftware.org/is/6/innosetup-6.5.4.exe
          # as pinned by surge-synthesizer/sst-cmake (innosetup/install_innosetup.cmake, EXPECTED_HASH)
          DOWNLOAD_SHA256: fa73bf47a4da250d185d07561c2bfda387e5e20db77e4570004cf6a133cc10b1
        run: python packaging\windows\fetch.py $env:DOWNLOAD_URL $env:DOWNLOAD_SHA256 "$env:DOWNLOADS\innosetup-$env:DOWNLOAD_VERSION.exe"

      # ---- unpack -------------------------------------------------------------------------------
      - name: Unpack Cura 4.13.1 (7-Zip reads the NSIS installer; nothing is installed)
        run: |
          7z x "$env:DOWNLOADS\cura-4.13.1.exe" "-obuild\cura" -y | Out-Null
          if ($LASTEXITCODE -ne 0) { throw "7-Zip could not unpack the Cura installer" }
          python packaging\windows\find_cura.py build\cura $env:GITHUB_ENV
          if ($LASTEXITCODE -ne 0) { exit 1 }

      - name: Cura definitions from the same release
        run: |
          python -m acetadesk.printing.slicing.cura_resources --install --from "$env:CURA_RESOURCES_DIR"
          if ($LASTEXITCODE -ne 0) { exit 1 }
          python -m acetadesk.printing.slicing.cura_resources

      - name: Unpack Mesa (its x64 folder holds opengl32.dll)
        run: |
          7z x "$env:DOWNLOADS\mesa-23.0.0.7z" "-obuild\mesa" -y | Out-Null
          if ($LASTEXITCODE -ne 0) { throw "7-Zip could not unpack Mesa" }
          if (-not (Test-Path build\mesa\x64\opengl32.dll)) { throw "no x64\opengl32.dll in the Mesa archive" }
          "ACETADESK_MESA_DIR=$PWD\build\mesa\x64" | Out-File -Append -Encoding utf8 $env:GITHUB_ENV

      - name: Install Inno Setup for this user
        run: |
          $p = Start-Process -Wait -PassThru "$env:DOWNLOADS\innosetup-6.5.4.exe" -ArgumentList "/VERYSILENT", "/SUPPRESSMSGBOXES", "/NORESTART", "/CURRENTUSER", "/DIR=$PWD\build\innosetup"
          if ($p.ExitCode -ne 0) { throw "the Inno Setup installer exited with $($p.ExitCode)" }
          if (-not (Test-Path build\innosetup\ISCC.exe)) { throw "no ISCC.exe after installing Inno Setup" }

      # ---- build --------------------------------------------------------------------------------
      - name: Bundle (PyInstaller, packaging/acetadesk.spec)
        run: |
          python -m PyInstaller --noconfirm --distpath dist --workpath build\pyinstaller packaging\acetadesk.spec
          if ($LASTEXITCODE -ne 0) { exit 1 }
          dist\AcetaDesk\acetadesk-cli.exe --version
          if ($LASTEXITCODE -ne 0) { exit 1 }

      - name: Installer (Inno Setup, packaging/windows/acetadesk.iss)
        run: |
          python packaging\write_version.py
          build\innosetup\ISCC.exe packaging\windows\acetadesk.iss
          if ($LASTEXITCODE -ne 0) { exit 1 }
          Get-ChildItem dist\AcetaDesk-*-windows-x64-setup.exe | ForEach-Object { "$($_.Name): $((Get-FileHash -Algorithm SHA256 $_).Hash.ToLower())" }

      # ---- the installed program, as a user gets it ---------------------------------------------
      - name: Install as a standard user would
        run: |
          $setup = (Get-ChildItem dist\AcetaDesk-*-windows-x64-setup.exe | Select-Object -First 1).FullName
          $p = Start-Process -Wait -PassThru $setup -ArgumentList "/VERYSILENT", "/SUPPRESSMSGBOXES", "/NORESTART", "/CURRENTUSER", "/LOG=$PWD\dist\install.log"
          if ($p.ExitCode -ne 0) { throw "the installer exited with $($p.ExitCode)" }
          $app = "$env:LOCALAPPDATA\Programs\AcetaDesk"
          if (-not (Test-Path "$app\acetadesk-cli.exe")) { throw "nothing installed in $app" }
          "ACETADESK_INSTALLED=$app" | Out-File -Append -Encoding utf8 $env:GITHUB_ENV

      - name: Installed program --version
        run: |
          & "$env:ACETADESK_INSTALLED\acetadesk-cli.exe" --version
          if ($LASTEXITCODE -ne 0) { exit 1 }

      - name: Installed program --self-test (sample case, filter, slice with the bundled CuraEngine)
        env:
          ACETADESK_HOME: ${{ runner.temp }}\acetadesk-home
        run: |
          & "$env:ACETADESK_INSTALLED\acetadesk-cli.exe" --self-test 2>&1 | Tee-Object -FilePath dist\self-test.txt
          if ($LASTEXITCODE -ne 0) { exit 1 }
          if (-not (Select-String -Quiet "_internal\\engine\\CuraEngine.exe" dist\self-test.txt)) { throw "the self-test did not use the bundled CuraEngine" }

      - name: Upload the installer
        if: always()
        uses: actions/upload-artifact@5d5d22a31266ced268874388b861e4b58bb5c2f3 # v4.3.1
        with:
          name: acetadesk-windows-x64
          if-no-files-found: warn
          path: |
            dist/AcetaDesk-*-windows-x64-setup.exe
            dist/pip-freeze.txt
            dist/install.log
            dist/self-test.txt
